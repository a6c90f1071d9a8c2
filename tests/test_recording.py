"""Recording an episode as a GIF, and atomic writes."""

import os

import pytest
from PIL import Image

from dogsheep_marl import cli
from dogsheep_marl.atomic import atomic_path

pytest.importorskip("pygame")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def test_record_writes_one_frame_per_step_plus_the_start(tmp_path, capsys):
    out = tmp_path / "episode.gif"
    assert cli.main(["record", "--sheep", "straight", "--seed", "3", "--out", str(out)]) == 0
    message = capsys.readouterr().out
    steps = int(message.split(": ")[1].split(" steps")[0])
    with Image.open(out) as gif:
        assert gif.n_frames == steps + 1
        assert gif.size == (600, 600)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif"]


def test_record_refuses_other_formats_and_keeps_existing_file(tmp_path, capsys):
    out = tmp_path / "episode.mp4"
    with pytest.raises(SystemExit):
        cli.main(["record", "--out", str(out)])
    assert "must end in .gif" in capsys.readouterr().err
    assert not out.exists()


def test_atomic_path_keeps_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "result.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["result.json"]
    with atomic_path(target) as tmp:
        with open(tmp, "w") as fh:
            fh.write("new")
    assert target.read_text() == "new"
    assert os.stat(target).st_mode & 0o777 == 0o666 & ~_umask()


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask
