"""The package installed from a wheel, away from the checkout, and the cluster path.

A wheel is built from a copy of the sources (so the build's ``build/`` and
``*.egg-info`` stay out of the checkout) and installed, without its
dependencies, into a fresh virtual environment in a temporary folder. The
third-party dependencies (torch, TorchRL, Hydra, ...) come from the project's
own environment through a ``.pth`` line: installing torch again would take
minutes, and a plain path line (unlike the editable install's ``.pth`` hook,
which is not run from there) cannot bring the checkout's ``dogsheep_marl``
back, as the first test checks. Then ``dogsheep`` runs from another temporary
folder as a user's would.

The cluster path: ``hydra/launcher=submitit_local`` runs the submitit plugin
that ``launcher=slurm`` uses, with submitit's local executor instead of sbatch.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import pytest
import torch

from dogsheep_marl import resources
from dogsheep_marl.report import preset, sweep

torch.set_num_threads(1)
CHECKOUT = resources.PACKAGE.parent  # the source tree the wheel is built from
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "dogsheep_marl", "configs", "train")
# Left out of the "nothing written in the checkout" check: caches and environments, not the project's files.
NOT_THE_PROJECT = {".git", ".venv", "__pycache__", ".pytest_cache", ".hypothesis", ".ruff_cache"}
# The installed reproduction takes 1-2.5 minutes (mostly the report's oracle grades; less once the session's
# oracle cache holds its tables): DOGSHEEP_SKIP_SLOW=1 skips it locally, never in CI (CI=true).
slow = pytest.mark.skipif(os.environ.get("DOGSHEEP_SKIP_SLOW") == "1" and os.environ.get("CI") != "true",
                          reason="DOGSHEEP_SKIP_SLOW=1 (it always runs in CI)")


def _files(root: Path, skip=NOT_THE_PROJECT) -> set[Path]:
    found = set()
    for folder, dirs, names in os.walk(root):
        dirs[:] = [d for d in dirs if d not in skip and not d.endswith(".egg-info")]
        found.update(Path(folder, n).relative_to(root) for n in names if not n.endswith(".pyc"))
    return found


def _setuptools_builds_this() -> bool:
    """Whether this environment's setuptools reads this pyproject.toml (an SPDX ``license`` string needs 77)."""
    try:
        return int(importlib.metadata.version("setuptools").split(".")[0]) >= 77
    except importlib.metadata.PackageNotFoundError:
        return False


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh venv with the project's wheel installed: ``(python, dogsheep, site_packages, wheel, seconds)``."""
    start = time.perf_counter()
    root = tmp_path_factory.mktemp("install")
    src = root / "src"
    src.mkdir()
    for name in SOURCES:
        path = CHECKOUT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        else:
            shutil.copy2(path, src / name)
    # This environment's setuptools if it can build the project, else pip's isolated build (which fetches one).
    isolation = ["--no-build-isolation"] if _setuptools_builds_this() else []
    quiet = ["--quiet", "--disable-pip-version-check"]
    subprocess.run([sys.executable, "-m", "pip", "wheel", *quiet, "--no-deps", *isolation, str(src), "-w", str(root / "dist")],
                   check=True, cwd=root)
    (wheel,) = (root / "dist").glob("dogsheep_marl-*.whl")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", *quiet, "--no-deps", "--no-index",
                    str(wheel)], check=True, cwd=root)
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "project-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python, venv / "bin" / "dogsheep", site, wheel, time.perf_counter() - start


def _env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    # The oracle cache: the session's temporary one (conftest.py), so tables solved here serve later tests.
    env["DOGSHEEP_CACHE_DIR"] = os.environ["DOGSHEEP_CACHE_DIR"]
    env["MPLCONFIGDIR"] = str(tmp / "mpl")
    return env


def test_the_wheel_holds_every_module_config_and_script_of_the_checkout(installed):
    python, _, site, wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    want = {f"dogsheep_marl/{p.as_posix()}" for p in _files(CHECKOUT / "dogsheep_marl") if p.suffix == ".py"}
    want |= {f"dogsheep_marl/configs/{p.as_posix()}" for p in _files(CHECKOUT / "configs") if p.suffix == ".yaml"}
    want |= {f"dogsheep_marl/train/{p.as_posix()}" for p in _files(CHECKOUT / "train") if p.suffix == ".py"}
    missing = sorted(want - names)
    assert not missing, f"the wheel lacks {missing}: a new subpackage goes into pyproject.toml's packages list"
    probe = ("import dogsheep_marl, dogsheep_marl.cli as cli; from dogsheep_marl import resources as r; "
             "print(dogsheep_marl.__file__); print(r.config_dir()); print(r.train_script('dqn'))")
    done = subprocess.run([str(python), "-c", probe], check=True, capture_output=True, text=True, cwd=site.parent)
    package, configs, script = (Path(line) for line in done.stdout.split())
    assert package == site / "dogsheep_marl" / "__init__.py"  # the fresh venv's copy, not the checkout's
    assert configs == site / "dogsheep_marl" / "configs" and (configs / "reproduce" / "smoke.yaml").is_file()
    assert script == site / "dogsheep_marl" / "train" / "dqn.py"


@slow
def test_dogsheep_reproduce_runs_installed_from_any_folder_writing_only_where_told(installed, tmp_path):
    python, dogsheep, site, _, install_seconds = installed
    work = tmp_path / "work"  # the user's current folder
    work.mkdir()
    checkout_before, site_before = _files(CHECKOUT), _files(site)
    env = _env(tmp_path)
    start = time.perf_counter()
    info = subprocess.run([str(dogsheep), "train", "dqn", "--info", "searchpath"], cwd=work, env=env,
                          capture_output=True, text=True)
    assert info.returncode == 0, info.stderr
    assert str(site / "dogsheep_marl" / "configs") in info.stdout  # Hydra reads the installed configs
    # Two tiny runs (one sweep of train/dqn.py), their report, and its oracle tables at one speed ratio.
    done = subprocess.run([str(dogsheep), "reproduce", "smoke", "improvement.speed_ratios=[2.0]", "--runs", "R",
                           "--out", "O"], cwd=work, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    print(f"build and install {install_seconds:.1f} s; dogsheep train --info and reproduce {time.perf_counter() - start:.1f} s")
    text = (work / "O" / "report.md").read_text()
    assert "Missing runs" not in text and "`dogsheep reproduce smoke" in text
    for model in ("dqn", "dqn_a"):
        results = json.loads((sweep.run_dir(work / "R", model, 2.0, 0) / "results.json").read_text())
        assert (results["model"], results["train_episodes"]) == (model, 10)
    assert sorted(p.name for p in work.iterdir()) == ["O", "R"]  # no runs/ or results/ beside them
    assert _files(CHECKOUT) - checkout_before == set()  # nothing new in the checkout
    assert _files(site) - site_before == set()  # nor in site-packages


def test_dogsheep_reproduce_defaults_to_the_current_folder_and_refuses_a_bad_preset(installed, tmp_path):
    _, dogsheep, site, _, _ = installed
    done = subprocess.run([str(dogsheep), "reproduce", "papr"], cwd=tmp_path, env=_env(tmp_path),
                          capture_output=True, text=True)
    assert done.returncode == 1 and done.stderr.strip().startswith("error: unknown preset 'papr'")
    assert str(site / "dogsheep_marl" / "configs" / "reproduce") in done.stderr
    bad = subprocess.run([str(dogsheep), "train", "dqm"], cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True)
    assert bad.returncode == 1 and "must be one of ['dqn', 'ddpg', 'population', 'selfplay', 'imitation']" in bad.stderr


# -- the cluster path: submitit's launcher, local executor ---------------------------------------
def test_the_slurm_launcher_config_composes_against_the_plugins_schema():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(resources.config_dir()), version_base="1.3"):
        cfg = compose("dqn", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=cpu"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (launcher.partition, launcher.cpus_per_task, launcher.tasks_per_node, launcher.nodes) == ("cpu", 1, 1, 1)
    assert "submitit_local" in preset.launchers() and preset.load("smoke", ["launcher=slurm"])["launcher"] == "slurm"


def test_a_submitit_launcher_without_the_plugin_is_refused_naming_the_extra(monkeypatch):
    find_spec = preset.importlib.util.find_spec
    monkeypatch.setattr(preset.importlib.util, "find_spec",
                        lambda name, *a: None if "submitit" in name else find_spec(name, *a))
    for launcher in ("slurm", "submitit_local"):
        with pytest.raises(preset.ConfigError, match=r'dogsheep-marl\[cluster\]'):
            preset.load("smoke", [f"launcher={launcher}"])
    assert preset.load("smoke", ["launcher=local"])["launcher"] == "local"


def test_a_submitit_sweep_trains_both_runs_and_a_rerun_skips_them(tmp_path):
    chosen = preset.load("smoke", ["launcher=submitit_local", "improvement.speed_ratios=[2.0]"])
    runs = tmp_path / "runs"
    planned = sweep.planned_runs(chosen)
    assert len(planned) == 2 and "hydra/launcher=submitit_local" in sweep.command([runs / "job0.json"], chosen, runs)
    first = sweep.run_sweeps(chosen, runs)
    saved = {}
    for model, eta, seed in planned:
        path = sweep.run_dir(runs, model, eta, seed) / "results.json"
        results = json.loads(path.read_text())
        assert (results["model"], results["train_episodes"]) == (model, 10)
        saved[path] = path.read_bytes()
    jobs = sorted(p for p in (runs / ".submitit").iterdir() if p.name != "%j")  # submitit also makes its template folder
    assert len(jobs) == first[0]["processes"]  # one submitit job per process, each with its own logs and pickled result
    assert all(list(job.glob("*_result.pkl")) and list(job.glob("*_log.out")) for job in jobs)
    second = sweep.run_sweeps(chosen, runs)
    assert all(path.read_bytes() == data for path, data in saved.items())  # not trained again
    logs = [p.read_text() for job in sorted((runs / ".submitit").iterdir()) if job not in jobs for p in job.glob("*_log.out")]
    assert len(logs) == len(jobs) and all(text.count("already finished with this config") == 2 // len(jobs) for text in logs)
    print(f"submitit sweep: {first[0]['wall_seconds']:.0f} s, rerun {second[0]['wall_seconds']:.0f} s")
