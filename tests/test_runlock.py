"""One writer per run directory (:mod:`dogsheep_marl.runlock`, taken by ``prepare_run_dir``).

A second process given a run directory in use is refused at once, with a
one-line error naming the directory and the holder, and changes nothing there;
the first goes on to its own result. A run killed while holding the lock does
not block its resume. Within one process the lock is re-entrant, and its file is
never taken for a run's output.

The holders here are either a light process that only takes the lock
(``HOLDER``, a fraction of a second to start) or the real training script paused
right after its first checkpoint write (``PAUSING``), so that every refusal and
kill lands while the lock is held, with no timing to guess. The training script's
processes are forked from the session's fork server (tests/forked.py), which has
imported the training stack once.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import forked
import pytest

from dogsheep_marl import runlock
from dogsheep_marl.errors import USER_ERRORS, ConfigError
from dogsheep_marl.runlock import LOCK_FILE, RunDirBusy
from dogsheep_marl.training.run_base import prepare_run_dir

# Takes the lock of argv[1], says so, and holds it until its stdin closes.
HOLDER = r'''
import sys
from dogsheep_marl import runlock
runlock.acquire(sys.argv[1])
print("held", flush=True)
sys.stdin.readline()
'''

# Takes the lock, forks a child that lives on, then waits: SIGKILL the parent and
# see whether the lock outlives it in the child.
FORKING = r'''
import os, sys, time
from dogsheep_marl import runlock
runlock.acquire(sys.argv[1])
ready, told = os.pipe()
child = os.fork()
if child == 0:  # fork has returned here: the at-fork hook has closed the lock's descriptor
    os.write(told, b"x")
    time.sleep(60)
    os._exit(0)
os.read(ready, 1)  # the child runs concurrently: wait until it is past fork
print("held", child, runlock.holds(sys.argv[1]), flush=True)
sys.stdin.readline()
'''

# The training script itself (argv[1:]), paused right after its first complete
# checkpoint write (checkpoint.pt or population.pt) until its stdin closes: the
# run holds its lock and has a checkpoint on disk. Only dogsheep_marl.atomic's
# atomic_path is patched (atomic_write, which every checkpoint write goes through,
# looks it up when it writes); no number the run computes changes.
PAUSING = r'''
import contextlib, os, runpy, sys
from dogsheep_marl import atomic

written, paused = atomic.atomic_path, []

@contextlib.contextmanager
def pausing(path):
    with written(path) as tmp:
        yield tmp
    if not paused and os.path.basename(path) in ("checkpoint.pt", "population.pt"):
        paused.append(path)
        print("runlock-probe: paused", flush=True)
        sys.stdin.readline()

atomic.atomic_path = pausing
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''

EPISODES = 20
RUN = ["logger=none", "logger.progress_bar=false", f"budget.train_episodes={EPISODES}", "budget.eval_episodes=100",
       "budget.eval_every=10", "budget.periodic_eval_episodes=50", "budget.checkpoint_every=4", "budget.log_every=5",
       "model.learning_starts=50", "model.updates_per_frame=0.5", "model.hidden=[16,16]", "model.batch_size=16"]


def hydras(name: str) -> bool:
    """Whether a run directory's file is Hydra's record of a launch (``.hydra/``, ``<job>.log``),
    which Hydra writes before any of the project's code runs (configs/dqn.yaml, ddpg.yaml and selfplay.yaml set hydra.output_subdir: null and log to the terminal)."""
    return name.startswith(".hydra/") or ("/" not in name and name.endswith(".log"))


def snapshot(folder: Path, with_hydras: bool = True) -> dict:
    """Every file under ``folder`` (but the lock file) and its bytes."""
    files = {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
             if p.is_file() and p.name != LOCK_FILE}
    return {name: data for name, data in files.items() if with_hydras or not hydras(name)}


@contextlib.contextmanager
def held_elsewhere(run_dir: Path, script: str = HOLDER):
    """Another process holding ``run_dir``'s lock for the block; yields it and its first line."""
    proc = subprocess.Popen([sys.executable, "-c", script, str(run_dir)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("held"), line
        yield proc, line
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)


def try_to_lock(run_dir: Path) -> subprocess.CompletedProcess:
    """Another process asking for ``run_dir``'s lock (and giving it back at its exit)."""
    code = "import sys\nfrom dogsheep_marl import runlock\nrunlock.acquire(sys.argv[1])\nprint('acquired')"
    return subprocess.run([sys.executable, "-c", code, str(run_dir)], capture_output=True, text=True, timeout=60)


def training(context, run_dir: Path, log: Path, *overrides, pause: bool = False) -> forked.Child:
    """``train/dqn.py run_dir=... *overrides`` (tiny), its stderr in ``log``: a process of its own,
    forked from the session's fork server (tests/forked.py: the training stack imported once)."""
    from dogsheep_marl.resources import train_script

    log.write_text("")
    return forked.Child(context, PAUSING if pause else forked.RUN_SCRIPT,
                        [train_script("dqn"), f"run_dir={run_dir}", *overrides, *RUN], run_dir.parent, log, stdin=True)


def finish(proc: forked.Child, log: Path) -> tuple[int, str]:
    """Let ``proc`` go on (a paused one resumes) and end; its exit code and stderr."""
    proc.communicate(input="\n", timeout=300)
    return proc.returncode, log.read_text()


def paused_training(context, run_dir: Path, log: Path, *overrides) -> forked.Child:
    """The real training script, started and waited for until it holds the lock with a checkpoint written."""
    proc = training(context, run_dir, log, *overrides, pause=True)
    for line in proc.stdout:
        if line == "runlock-probe: paused\n":
            return proc
    code, err = finish(proc, log)
    raise AssertionError(f"the run ended (exit {code}) before its first checkpoint:\n{err[-3000:]}")


# -- two processes, one run directory: the two main jobs ----------------------------------
def test_a_second_run_in_a_run_dir_in_use_is_refused_at_once_and_the_first_keeps_its_result(tmp_path, fork_server):
    run_dir = tmp_path / "run"
    first = paused_training(fork_server, run_dir, tmp_path / "first.log", "seed=0")
    try:
        on_disk = snapshot(run_dir, with_hydras=False)
        assert on_disk, "the first run wrote its checkpoint"
        second = training(fork_server, run_dir, tmp_path / "second.log", "seed=1")
        code, err = finish(second, tmp_path / "second.log")  # the first is paused: a second that waited would hang
        assert first.poll() is None  # it was refused while the first held the directory
        assert code != 0
        message = err.strip().splitlines()[-1]
        assert message.startswith("error: run_dir ") and str(run_dir) in message and "in use" in message, err[-3000:]
        assert f"pid {first.pid}," in message and "since " in message and "s ago" in message
        assert f"run_dir={run_dir} seed=0" in message  # the holder's command line
        assert snapshot(run_dir, with_hydras=False) == on_disk  # the second changed nothing of the run's
    finally:
        code, err = finish(first, tmp_path / "first.log")  # the first goes on
    assert code == 0, err[-3000:]
    results = json.loads((run_dir / "results.json").read_text())
    assert (results["seed"], results["train_episodes"]) == (0, EPISODES)
    assert not (run_dir / LOCK_FILE).exists()  # a run that ends removes its lock file


def test_a_refused_launch_leaves_the_holders_hydra_record_alone(tmp_path, fork_server):
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text("seed: 0  # the holder's\n")
    with held_elsewhere(run_dir):
        code, err = finish(training(fork_server, run_dir, tmp_path / "second.log", "seed=1"), tmp_path / "second.log")
    assert code != 0 and "is in use" in err, err[-3000:]
    assert sorted(snapshot(run_dir)) == [".hydra/config.yaml"]
    assert (run_dir / ".hydra" / "config.yaml").read_text() == "seed: 0  # the holder's\n"


def test_a_run_killed_while_holding_the_lock_is_resumed(tmp_path, fork_server):
    run_dir = tmp_path / "run"
    killed = paused_training(fork_server, run_dir, tmp_path / "killed.log", "seed=0")
    killed.kill()  # SIGKILL, with its checkpoint written and its lock held
    assert killed.wait(timeout=60) == -signal.SIGKILL
    assert f"pid: {killed.pid}\n" in (run_dir / LOCK_FILE).read_text()  # the dead holder's text is left ...
    from dogsheep_marl.training.loop import main

    with pytest.raises(SystemExit) as exit_info:  # ... but not taken for a live holder: run again without
        main(hydra_config("dqn", f"run_dir={run_dir}", "seed=0", *RUN))  # resume=true, the run is told to resume
    message = str(exit_info.value.code)
    assert message.startswith("error: ") and "resume=true" in message and "in use" not in message, message
    runlock.release(run_dir)  # this process took the lock on the way
    assert not runlock.holds(run_dir)
    code, err = finish(training(fork_server, run_dir, tmp_path / "resumed.log", "seed=0", "resume=true"),
                       tmp_path / "resumed.log")
    assert code == 0, err[-3000:]
    results = json.loads((run_dir / "results.json").read_text())
    assert (results["seed"], results["train_episodes"]) == (0, EPISODES)
    assert not (run_dir / LOCK_FILE).exists()


# -- every trainer locks, before it reads or removes anything ------------------------------------
PLANTED = {"checkpoint.pt": b"the holder's checkpoint", "population.pt": b"the holder's population state",
           "results.json": b'{"config": {}}', "dog.pt": b"the holder's dog", "sheep.pt": b"the holder's sheep"}


def hydra_config(primary: str, *overrides):
    from hydra import compose, initialize_config_dir

    configs = str(Path(__file__).resolve().parents[1] / "configs")
    with initialize_config_dir(config_dir=configs, version_base="1.3"):
        return compose(config_name=primary, overrides=list(overrides))


@pytest.mark.parametrize("overwrite", [False, pytest.param(True, id="overwrite")])
@pytest.mark.parametrize(("module", "extra"), [
    ("loop", []),  # train/dqn.py's default: the population trainer
    ("loop", ["trainer=collector"]),
    ("selfplay", []),
    ("selfplay", ["trainer=collector"]),
])
def test_every_trainer_refuses_a_run_dir_in_use_before_touching_it(module, extra, overwrite, tmp_path, request):
    import importlib

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for name, data in PLANTED.items():
        (run_dir / name).write_bytes(data)
    main = importlib.import_module(f"dogsheep_marl.training.{module}").main
    cfg = hydra_config("dqn" if module == "loop" else "selfplay", f"run_dir={run_dir}", "logger=none",
                       f"overwrite={str(overwrite).lower()}", *extra)
    with held_elsewhere(run_dir) as (holder, _):
        with pytest.raises(SystemExit) as exit_info:
            main(cfg)
    message = str(exit_info.value.code)
    assert message.startswith(f"error: run_dir {str(run_dir)!r} is in use") and "\n" not in message, message
    assert f"pid {holder.pid}," in message
    assert snapshot(run_dir) == {name: data for name, data in PLANTED.items()}


# -- the lock itself -----------------------------------------------------------------------------
def test_the_refusal_names_the_holder_and_is_a_config_error(tmp_path):
    with held_elsewhere(tmp_path / "run") as (holder, _):
        with pytest.raises(RunDirBusy) as refused:
            prepare_run_dir(str(tmp_path / "run"), overwrite=True, resume=False)
    assert isinstance(refused.value, ConfigError) and isinstance(refused.value, USER_ERRORS)
    message = str(refused.value)
    assert str(tmp_path / "run") in message and f"pid {holder.pid}," in message  # same host: no host named
    assert f"command: {sys.executable} -c" in message and "since 20" in message
    assert prepare_run_dir(str(tmp_path / "run"), overwrite=False, resume=False) is False  # free once it ended
    runlock.release(tmp_path / "run")


def test_a_process_holds_its_run_dirs_reentrantly_and_others_are_refused(tmp_path):
    a, b = tmp_path / "member0", tmp_path / "member1"
    (tmp_path / "alias").symlink_to(a, target_is_directory=True)
    # A population: each member's directory, the population's state in the first one, a member prepared twice.
    for d in (a, b):
        assert prepare_run_dir(str(d), overwrite=False, resume=True) is False
    runlock.acquire(a)
    assert prepare_run_dir(str(a) + "/.", overwrite=True, resume=False) is False
    assert prepare_run_dir(str(tmp_path / "alias"), overwrite=False, resume=False) is False  # the same lock file
    for d in (a, b):
        other = try_to_lock(d)
        assert other.returncode != 0 and f"pid {os.getpid()}," in other.stderr, other.stderr
    for _ in range(4):
        runlock.release(a)
    assert not runlock.holds(a) and not (a / LOCK_FILE).exists()  # the last release frees it
    assert try_to_lock(a).returncode == 0
    assert runlock.holds(b)
    runlock.release(b)
    assert try_to_lock(b).returncode == 0


def test_the_lock_file_is_no_run_output(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / LOCK_FILE).write_text("pid: 1\n")  # left by a killed run
    assert prepare_run_dir(str(run_dir), overwrite=False, resume=False) is False  # not a run to resume or refuse
    for name in ("checkpoint.pt", "results.json"):
        (run_dir / name).write_bytes(b"old")
    with runlock.held(run_dir):  # a second prepare of the same run, as a resumed population does
        assert prepare_run_dir(str(run_dir), overwrite=True, resume=False) is False
        assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_FILE]  # overwrite=true kept the lock ...
        assert try_to_lock(run_dir).returncode != 0  # ... held
    runlock.release(run_dir)  # the two prepare_run_dir's acquisitions
    assert runlock.holds(run_dir)
    runlock.release(run_dir)
    assert not runlock.holds(run_dir) and list(run_dir.iterdir()) == []


def test_a_stale_lock_file_naming_a_live_process_is_taken_over(tmp_path):
    """Only the kernel's lock counts: a file whose text names a live process (here
    this test's parent) but that no one holds is taken, and then names its new holder."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / LOCK_FILE).write_text(f"pid: {os.getppid()}\nhost: {socket.gethostname()}\nsince: 2020-01-01\n"
                                     "command: another run\n")
    with runlock.held(run_dir):
        text = (run_dir / LOCK_FILE).read_text()
        assert f"pid: {os.getpid()}\n" in text and "another run" not in text
    assert not runlock.holds(run_dir)


def test_a_forked_child_does_not_keep_a_killed_parents_lock(tmp_path):
    run_dir = tmp_path / "run"
    with held_elsewhere(run_dir, FORKING) as (parent, line):
        child = int(line.split()[1])
        try:
            os.kill(parent.pid, signal.SIGKILL)
            parent.wait(timeout=30)
            with runlock.held(run_dir):  # the child lives on, and holds nothing
                os.kill(child, 0)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child, signal.SIGKILL)
