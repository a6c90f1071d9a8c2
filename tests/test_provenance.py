"""Provenance: code hashes that ignore comments and docstrings, and no machine path in what ships."""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest
import torch

from dogsheep_marl import provenance

REPO = Path(__file__).resolve().parents[1]
# Absolute paths of a machine: a POSIX home, root, tmp or work folder, or a Windows drive.
MACHINE_PATH = re.compile(r"(?<![\w.])(/home/|/root/|/work/|/tmp/|/Users/|[A-Z]:\\\\)")


def _digest(source: str) -> str:
    return ast.dump(provenance._strip_docstrings(ast.parse(source)), include_attributes=False)


def test_a_comment_or_docstring_does_not_change_the_code_hash_but_code_does():
    code = 'def f(x):\n    """Twice x."""\n    return 2 * x\n'
    assert _digest(code) == _digest('def f(x):  # doubled\n    """Two times x, documented anew."""\n\n    return 2 * x\n')
    assert _digest(code) != _digest('def f(x):\n    """Twice x."""\n    return 3 * x\n')
    assert _digest(code) != _digest('def f(x):\n    return "Twice x."\n')  # a returned string is code


def test_the_code_hashes_name_the_modules_that_decide_results():
    hashes = provenance.provenance()["code_hash"]
    assert set(hashes) == {"training", "grade", "imitation", "selfplay"} and len(set(hashes.values())) == 4
    for group, names in provenance.CODE_GROUPS.items():
        assert "rules.py" in names and all((provenance.PACKAGE / n).is_file() for n in names), group
    assert "grading.py" in provenance.CODE_GROUPS["grade"] and "training/learner.py" in provenance.CODE_GROUPS["training"]
    assert "training/imitation.py" in provenance.CODE_GROUPS["imitation"]
    assert "training/imitation.py" not in provenance.CODE_GROUPS["training"]  # the learners' runs do not depend on it
    # Every self-play module that decides a run's networks or numbers, and none of them in the learners' group
    # (the curve's figure and the cross-play, which plays finished runs, decide neither).
    deciding = {f"training/{p.name}" for p in (provenance.PACKAGE / "training").glob("selfplay*.py")} \
        - {"training/selfplay_plot.py", "training/selfplay_crossplay.py"} | {"training/opponent_pool.py"}
    assert deciding <= set(provenance.CODE_GROUPS["selfplay"]) and not deciding & set(provenance.CODE_GROUPS["training"])
    with pytest.raises(ValueError, match="code group"):
        provenance.code_hash("nope")


def _committed() -> list[Path]:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z"], capture_output=True, check=True, text=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [REPO / p for p in out.stdout.split("\0") if p]


def _strings(value):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _strings(k)
            yield from _strings(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _strings(v)
    elif isinstance(value, str):
        yield value


def test_no_committed_file_holds_a_path_of_a_machine():
    offenders = []
    for path in _committed():
        if not path.is_file() or path.suffix in (".png", ".gif") or path.name == Path(__file__).name:
            continue
        if path.suffix == ".pt":
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
            found = [s for s in _strings({k: v for k, v in ckpt.items() if k != "policy"}) if s.startswith("/") or MACHINE_PATH.search(s)]
        else:
            try:
                text = path.read_text()
            except UnicodeDecodeError:
                continue
            found = MACHINE_PATH.findall(text)
        if found:
            offenders.append(f"{path.relative_to(REPO)}: {found[:3]}")
    assert not offenders, offenders
