"""Safe under bad input and long use: the oracle's cost guard, the bounded and
self-healing oracle cache, and errors that say what is wrong (or keep their
traceback when they are bugs)."""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from pathlib import Path

import forked
import numpy as np
import pytest
import torch

from dogsheep_marl import atomic, errors
from dogsheep_marl.analysis import oracle, oracle_cache
from dogsheep_marl.analysis.oracle import OracleTooLarge, Resolution, solve
from dogsheep_marl.analysis.oracle_grid import LayerGrid
from dogsheep_marl.errors import USER_ERRORS, CheckpointError, ConfigError
from dogsheep_marl.params import GameParams

torch.set_num_threads(1)

SMALL = Resolution(n_theta=120, n_actions=9, refine=2, radial=1)
FIXED = GameParams(speed_ratio=3.0, sheep_action="fixed")  # a 0.1 s solve at SMALL
# A table that is rebuilt dozens of times: the same four arrays in the same file layout as FIXED's at
# SMALL, a twelfth of its size (about 110 kB), so each rebuild costs a fraction of FIXED's.
QUICK = GameParams(speed_ratio=1.5, sheep_action="fixed")
QUICK_RESOLUTION = Resolution(n_theta=40, n_actions=9, refine=2, radial=1)


def tables(solution):
    return solution.margin.copy(), solution.solver.steps.copy()


def assert_same_tables(a, b):
    for x, y in zip(tables(a), tables(b)):
        np.testing.assert_array_equal(x, y)


def npz_files(folder: Path):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


# -- the cost guard --------------------------------------------------------------------------
def test_a_huge_table_is_refused_at_once_naming_what_makes_it_large(monkeypatch):
    params = GameParams(dog_speed=1)
    cost = oracle.estimate_cost(params)
    assert cost.shape == (160_001, 720) and cost.bytes == 160_001 * 720 * 4 * 2  # about 922 MB
    assert [c[0] for c in cost.causes] == ["dog_speed"]

    class NoGrid(LayerGrid):
        def __init__(self, *args, **kwargs):
            raise AssertionError("the guard let the solve start")

    monkeypatch.setattr(oracle, "LayerGrid", NoGrid)
    start = time.perf_counter()
    with pytest.raises(OracleTooLarge) as refused:
        solve(params)
    assert time.perf_counter() - start < 0.5
    message = str(refused.value)
    for part in ("dog_speed=1.0", "160,001 x 720", "922 MB", "limit 200 MB", "allow_large=True", "DOGSHEEP_ORACLE_MAX_MB=922"):
        assert part in message
    assert isinstance(refused.value, ValueError) and isinstance(refused.value, USER_ERRORS)
    assert oracle.OracleTooLarge is errors.OracleTooLarge


@pytest.mark.parametrize("changes, culprit", [
    ({"radius": 2000.0}, "radius=2000.0"),
    ({"speed_ratio": 30.0}, "speed_ratio=30.0"),
    ({"dog_speed": 2.0, "speed_ratio": 3.0}, "dog_speed=2.0"),
])
def test_the_message_names_the_parameter_that_makes_it_large(changes, culprit):
    with pytest.raises(OracleTooLarge, match=culprit):
        solve(GameParams(**changes))


def test_too_slow_names_the_actions_tried():
    params = GameParams(speed_ratio=4.5, sheep_action="discrete", n_deflections=400)
    cost = oracle.estimate_cost(params)
    assert cost.bytes < 200e6 and cost.seconds > 120 and cost.causes[0][0] == "n_deflections"
    with pytest.raises(OracleTooLarge, match=r"time over the limit.*n_deflections=400.*DOGSHEEP_ORACLE_MAX_SECONDS"):
        solve(params, cache=False)


@pytest.mark.parametrize("seed", range(5))
def test_the_estimate_is_the_grid_the_solver_builds(seed):
    rng = np.random.default_rng(seed)
    params = GameParams(radius=float(rng.uniform(50, 400)), dog_speed=float(rng.uniform(4, 40)),
                        speed_ratio=float(rng.uniform(1.2, 5)))
    resolution = Resolution(n_theta=2 * int(rng.integers(4, 800)), radial=int(rng.integers(1, 4)))
    cost = oracle.estimate_cost(params, resolution)
    grid = LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    assert cost.shape == grid.shape and cost.bytes == 2 * np.zeros(grid.shape, np.float32).nbytes


def test_the_limits_are_configurable_and_do_not_change_the_result(monkeypatch, tmp_path):
    reference = solve(FIXED, resolution=SMALL, cache=False, allow_large=True)
    monkeypatch.setenv(oracle.MAX_MB_ENV, "0.001")
    with pytest.raises(OracleTooLarge, match="limit 0 MB"):
        solve(FIXED, resolution=SMALL, cache=False)
    assert_same_tables(solve(FIXED, resolution=SMALL, cache=False, max_bytes=float("inf")), reference)
    assert_same_tables(solve(FIXED, resolution=SMALL, cache=tmp_path, allow_large=True), reference)
    monkeypatch.setenv(oracle.MAX_MB_ENV, "inf")
    # The time limit is checked only when the sweep must run: a cached table loads.
    with pytest.raises(OracleTooLarge, match="time over the limit"):
        solve(FIXED, resolution=SMALL, cache=False, max_seconds=0)
    assert_same_tables(solve(FIXED, resolution=SMALL, cache=tmp_path, max_seconds=0), reference)
    monkeypatch.setenv(oracle.MAX_SECONDS_ENV, "0")
    with pytest.raises(OracleTooLarge, match="time over the limit"):
        solve(FIXED, resolution=SMALL, cache=False)
    for name, value in ((oracle.MAX_MB_ENV, "lots"), (oracle.MAX_SECONDS_ENV, "-1"), (oracle_cache.MAX_MB_ENV, "nan")):
        monkeypatch.setenv(name, value)
        with pytest.raises(ConfigError, match=name):
            solve(FIXED, resolution=SMALL, cache=tmp_path)
        monkeypatch.delenv(name)
    with pytest.raises(ValueError, match="allow_large"):
        solve(FIXED, resolution=SMALL, allow_large="yes")
    with pytest.raises(ValueError, match="max_bytes"):
        solve(FIXED, resolution=SMALL, max_bytes=-1)


# -- the cache key ---------------------------------------------------------------------------
def test_the_key_is_a_function_of_the_declared_fields_only(tmp_path, monkeypatch):
    fields = oracle.cache_fields(FIXED, SMALL, "0" * 64, 1.0)
    assert set(fields) == {"solver", "game", "sheep_action", "fixed_deflection", "n_deflections", "dog",
                           "resolution", "safety"}
    assert fields["solver"] == oracle.SOLVER_VERSION and oracle.CODE_VERSION == oracle.SOLVER_VERSION
    # Nothing but those fields: the same inputs give this key on every machine and in every
    # checkout, whatever the comments in the sources say.
    assert oracle_cache.make_key(fields) == "3c8fe014c435e9fcd79addddb6d5017bb64b086c8db1c550ae98a390288eec13"
    # solve's key is exactly that function of its inputs, and reads no source file.
    real_read_text = Path.read_text

    def no_sources(path, *args, **kwargs):
        if str(path).endswith(".py"):
            raise AssertionError(f"the key read {path}")
        return real_read_text(path, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", no_sources)
    solution = solve(FIXED, resolution=SMALL, cache=tmp_path)
    dog = oracle.dog_on_grid(oracle.scripted_dog(FIXED), solution.grid)
    digest = hashlib.sha256(dog.tobytes()).hexdigest()
    assert solution.key == oracle_cache.make_key(oracle.cache_fields(FIXED, SMALL, digest, solution.safety))
    # A declared bump orphans the tables; nothing else does.
    monkeypatch.setattr(oracle, "SOLVER_VERSION", oracle.SOLVER_VERSION + 1)
    assert solve(FIXED, resolution=SMALL, cache=tmp_path).key != solution.key


def test_report_provenance_still_reads_code_version():
    from dogsheep_marl.report import evaluations

    assert evaluations.oracle.CODE_VERSION == oracle.SOLVER_VERSION


# -- corrupt files ---------------------------------------------------------------------------
def damage(data: bytes, rng) -> bytes:
    """``data`` truncated, bit-flipped, overwritten or zeroed at a random offset:
    anywhere, or (a third of the time each) in the first or last 2 kB, where the
    zip's and the arrays' headers, the key and the checksum are."""
    kind = rng.integers(4)
    where = rng.integers(3)
    edge = int(rng.integers(0, min(2048, len(data))))
    at = int(rng.integers(0, len(data))) if where == 0 else edge if where == 1 else len(data) - 1 - edge
    if kind == 0:  # truncated
        return data[:at]
    if kind == 1:  # one flipped bit
        out = bytearray(data)
        out[at] ^= 1 << int(rng.integers(8))
        return bytes(out)
    if kind == 2:  # a run of random bytes
        n = int(rng.integers(1, 64))
        return data[:at] + rng.bytes(n) + data[at + n:]
    return data[:at] + bytes(len(data) - at)  # zeroed from there on


def test_files_damaged_at_random_offsets_are_rebuilt_identically(tmp_path):
    first = solve(QUICK, resolution=QUICK_RESOLUTION, cache=tmp_path)
    path = oracle_cache.path_for(first.key, tmp_path)
    clean = path.read_bytes()
    rng = np.random.default_rng(20240611)
    for case in range(40):
        path.write_bytes(b"" if case == 0 else damage(clean, rng))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            again = solve(QUICK, resolution=QUICK_RESOLUTION, cache=tmp_path)
        assert_same_tables(again, first)
        assert all(path.name in str(w.message) for w in caught if w.category is RuntimeWarning)
        stored = oracle_cache.load(first.key, tmp_path)  # rebuilt whole (or the damage was harmless)
        np.testing.assert_array_equal(stored["margin"], first.margin)
        np.testing.assert_array_equal(stored["steps"], first.solver.steps)
    assert npz_files(tmp_path) == [path.name]


def test_a_folder_in_place_of_the_file_gives_warnings_not_a_crash(tmp_path):
    reference = solve(FIXED, resolution=SMALL, cache=False)
    path = oracle_cache.path_for(reference.key, tmp_path)
    path.mkdir(parents=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert_same_tables(solve(FIXED, resolution=SMALL, cache=tmp_path), reference)
    messages = [str(w.message) for w in caught if w.category is RuntimeWarning]
    assert len(messages) == 2 and "is corrupt" in messages[0] and "could not store" in messages[1]


# -- writes that fail halfway ----------------------------------------------------------------
class _FailingOs:
    """``os`` as :mod:`dogsheep_marl.atomic` sees it, with ``os.replace`` failing."""

    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def replace(src, dst):
        raise OSError(28, "No space left on device (simulated)")


def test_a_failed_replace_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    key = "a" * 64
    path = oracle_cache.store(key, {"margin": np.arange(6.0)}, tmp_path)
    before = path.read_bytes()
    monkeypatch.setattr(atomic, "os", _FailingOs())
    with pytest.raises(OSError, match="simulated"):
        oracle_cache.store(key, {"margin": np.zeros(6)}, tmp_path)
    assert path.read_bytes() == before and npz_files(tmp_path) == [path.name]  # no temporary file left
    monkeypatch.setattr(atomic, "os", os)
    np.testing.assert_array_equal(oracle_cache.load(key, tmp_path)["margin"], np.arange(6.0))


def test_a_write_dying_halfway_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    key = "b" * 64
    path = oracle_cache.store(key, {"margin": np.arange(6.0)}, tmp_path)
    before = path.read_bytes()
    real_savez = np.savez

    def half_then_fail(handle, **arrays):
        real_savez(handle, **arrays)
        handle.truncate(handle.tell() // 2)
        raise OSError(5, "I/O error (simulated)")

    monkeypatch.setattr(oracle_cache.np, "savez", half_then_fail)
    with pytest.raises(OSError, match="simulated"):
        oracle_cache.store(key, {"margin": np.zeros(6)}, tmp_path)
    assert path.read_bytes() == before and npz_files(tmp_path) == [path.name]


def test_a_solve_whose_cache_cannot_be_written_warns_and_answers(tmp_path, monkeypatch):
    reference = solve(FIXED, resolution=SMALL, cache=False)
    monkeypatch.setattr(atomic, "os", _FailingOs())
    with pytest.warns(RuntimeWarning, match="could not store"):
        assert_same_tables(solve(FIXED, resolution=SMALL, cache=tmp_path), reference)
    assert npz_files(tmp_path) == []


# -- the size cap ----------------------------------------------------------------------------
def test_the_cache_evicts_the_least_recently_used_files(tmp_path, monkeypatch):
    arrays = {"margin": np.zeros(10_000, np.float32)}  # about 40 kB a file
    keys = [c * 64 for c in "abcd"]
    for age, key in zip((400, 300), keys[:2]):
        path = oracle_cache.store(key, arrays, tmp_path)
        os.utime(path, (time.time() - age,) * 2)
    size = path.stat().st_size
    (tmp_path / "notes.txt").write_text("not the cache's")  # never counted, never deleted
    (tmp_path / "mine.npz").write_bytes(bytes(10 * size))
    assert oracle_cache.load(keys[0], tmp_path) is not None  # a is used: b is now the least recent
    oracle_cache.store(keys[2], arrays, tmp_path, max_bytes=2.5 * size)
    assert npz_files(tmp_path) == sorted(["mine.npz", "notes.txt", f"{keys[0]}.npz", f"{keys[2]}.npz"])
    # The cap from the environment; the file just written stays even when it alone is over it.
    monkeypatch.setenv(oracle_cache.MAX_MB_ENV, "0")
    oracle_cache.store(keys[3], arrays, tmp_path)
    assert npz_files(tmp_path) == sorted(["mine.npz", "notes.txt", f"{keys[3]}.npz"])
    assert oracle_cache.size_cap() == 0 and oracle_cache.evict(tmp_path, 0, keep=None) == [tmp_path / f"{keys[3]}.npz"]
    monkeypatch.delenv(oracle_cache.MAX_MB_ENV)
    assert oracle_cache.size_cap() == 2000e6


def test_solves_keep_the_cache_under_its_cap(tmp_path, monkeypatch):
    monkeypatch.setenv(oracle_cache.MAX_MB_ENV, "0.1")  # one SMALL table (about 1.4 MB) is already over
    first = solve(FIXED, resolution=SMALL, cache=tmp_path)
    second = solve(FIXED.replace(speed_ratio=2.5), resolution=SMALL, cache=tmp_path)
    assert npz_files(tmp_path) == [f"{second.key}.npz"]
    assert_same_tables(solve(FIXED, resolution=SMALL, cache=tmp_path), first)  # evicted, so solved again


def test_every_test_writes_its_cache_in_a_temporary_folder(session_cache_dir):
    folder = oracle_cache.cache_dir()
    assert folder.is_relative_to(session_cache_dir) and not folder.is_relative_to(Path.home() / ".cache")


# -- dedicated errors ------------------------------------------------------------------------
def test_dedicated_errors_are_value_errors_importable_where_they_were():
    from dogsheep_marl import training
    from dogsheep_marl.training import checkpoint

    assert checkpoint.CheckpointError is CheckpointError is training.CheckpointError
    assert all(issubclass(e, ValueError) for e in USER_ERRORS)


def test_bad_configs_and_presets_raise_config_error():
    from dogsheep_marl.report import preset
    from dogsheep_marl.training import resolve_config
    from dogsheep_marl.training.selfplay_config import resolve_selfplay_config

    with pytest.raises(ConfigError, match="unknown preset 'papr'"):
        preset.load("papr")
    with pytest.raises(ConfigError, match="preset override"):
        preset.load("smoke", ["n_jobs"])
    with pytest.raises(ConfigError, match="config must be a mapping"):
        resolve_config(5)
    with pytest.raises(ConfigError, match="dog_model"):
        resolve_selfplay_config({"seed": 0})


def hydra_config(primary: str, *overrides):
    from hydra import compose, initialize_config_dir

    configs = str(Path(__file__).resolve().parents[1] / "configs")
    with initialize_config_dir(config_dir=configs, version_base="1.3"):
        return compose(config_name=primary, overrides=list(overrides))


@pytest.mark.parametrize(("module", "extra", "buggy"), [
    ("loop", [], ("run_loop", "BatchedDogSheepEnv")),        # the default trainer (the run loop)
    ("loop", ["trainer=collector"], ("loop", "make_env")),
    ("selfplay", [], ("run_loop", "BatchedDogSheepEnv")),  # self-play's default trainer (the run loop)
    ("selfplay", ["trainer=collector"], ("selfplay_collector", "make_env")),
])
def test_main_gives_one_line_for_a_bad_config_and_a_traceback_for_a_bug(module, extra, buggy, tmp_path, monkeypatch):
    import importlib

    main_module = importlib.import_module(f"dogsheep_marl.training.{module}")
    primary = "dqn" if module == "loop" else "selfplay"
    with pytest.raises(SystemExit) as exit_info:
        main_module.main(hydra_config(primary, f"run_dir={tmp_path / 'bad'}", "+learning_rate=1", *extra))
    message = str(exit_info.value.code)
    assert message.startswith("error: unknown config key") and "\n" not in message
    assert exit_info.value.__cause__ is None and exit_info.value.__suppress_context__

    def a_bug(*args, **kwargs):
        raise ValueError("a bug deep in training")

    monkeypatch.setattr(importlib.import_module(f"dogsheep_marl.training.{buggy[0]}"), buggy[1], a_bug)
    with pytest.raises(ValueError, match="a bug deep in training") as raised:
        main_module.main(hydra_config(primary, f"run_dir={tmp_path / 'bug'}", "logger=none", *extra))
    assert not isinstance(raised.value, USER_ERRORS)
    assert any(entry.name == "a_bug" for entry in raised.traceback)  # the traceback reaches the bug


# -- a training run killed (SIGKILL) at random points and resumed ----------------------------
# The child is the training script itself (train/dqn.py, through the same path `dogsheep train dqn`
# takes) under a small wrapper that only announces what it does on stdout: when training starts,
# when a checkpoint write starts, when it is half written (pausing there 0.25 s, so that a kill can
# land inside the write), and when it is done. The wrapper changes no number the run computes.
# Each run is a process of its own, forked from the session's fork server (tests/forked.py: the
# training stack imported once, not in every child).
FAULT_WRAPPER = r'''
import runpy, sys, time
from dogsheep_marl.training import checkpoint, loop, population, run_loop

def say(*words):
    print("fault-probe:", *words, flush=True)

writes = 0
atomic_write = checkpoint.atomic_write

def announced_write(path, write, mode="wb"):
    global writes
    writes += 1
    n = writes
    say("start", n)

    class Pausing:  # the file torch.save writes to: stops once, part of the way in
        def __init__(self, fh):
            self.fh, self.written, self.paused = fh, 0, False

        def write(self, data):
            count = self.fh.write(data)
            self.written += len(data)
            if not self.paused and self.written >= 8192:
                self.paused = True
                self.fh.flush()
                say("half", n)
                time.sleep(0.25)
            return count

        def __getattr__(self, name):
            return getattr(self.fh, name)

    atomic_write(path, lambda fh: write(Pausing(fh)), mode)
    say("done", n)

checkpoint.atomic_write = run_loop.atomic_write = announced_write

def announcing(cls):
    train = cls.train

    def announced_train(self):
        say("training")
        return train(self)

    cls.train = announced_train

announcing(loop.TrainingRun)
announcing(population.Population)
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''
KILL_EPISODES, KILL_EVERY = 40, 4  # about ten checkpoints to land between
KILL_RUN = ["logger=none", "logger.progress_bar=false", f"budget.train_episodes={KILL_EPISODES}",
            "budget.eval_episodes=100", "budget.eval_every=10", "budget.periodic_eval_episodes=50",
            f"budget.checkpoint_every={KILL_EVERY}", "budget.log_every=5", "model.learning_starts=50",
            "model.updates_per_frame=0.5", "model.hidden=[16,16]", "model.batch_size=16"]
DECIDED = ("train_episodes", "train_frames", "updates", "grade", "learning_curve")  # not the timings


def _training_child(context, run_dir: Path, log: Path, trainer: str):
    from dogsheep_marl.resources import train_script

    argv = [train_script("dqn"), f"run_dir={run_dir}", "resume=true", f"trainer={trainer}", *KILL_RUN]
    return forked.Child(context, FAULT_WRAPPER, argv, run_dir.parent, log)


def _probe_lines(proc, events):
    for line in proc.stdout:
        fields = tuple(line.split()[1:])
        if line.startswith("fault-probe:") and line.endswith("\n") and fields:  # a line the kill cut is no event
            events.put(fields)
    events.put(None)


def _run_and_kill(context, run_dir: Path, log: Path, trigger, delay: float, trainer: str) -> tuple[list, int]:
    """Start the run (resuming what is on disk), SIGKILL it ``delay`` seconds after the probe
    event ``trigger``; returns every probe event it printed and its exit code."""
    import queue
    import signal
    import threading

    proc = _training_child(context, run_dir, log, trainer)
    events: queue.Queue = queue.Queue()
    reader = threading.Thread(target=_probe_lines, args=(proc, events), daemon=True)
    reader.start()
    seen, deadline = [], time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            try:
                event = events.get(timeout=1)
            except queue.Empty:
                continue
            if event is None:
                break  # the run ended before its kill
            seen.append(event)
            if event == trigger:
                time.sleep(delay)
                os.kill(proc.pid, signal.SIGKILL)
                break
    finally:
        if proc.poll() is None and seen[-1:] != [trigger]:
            proc.kill()  # the deadline passed
        code = proc.wait(timeout=60)
        reader.join(timeout=60)
    while not events.empty():  # what it printed between the trigger and its death
        event = events.get()
        if event is not None:
            seen.append(event)
    return seen, code


def _on_disk(run_dir: Path) -> dict:
    from dogsheep_marl.training.checkpoint import read_checkpoint

    path, state = run_dir / "checkpoint.pt", run_dir / "population.pt"  # the population's, while it trains
    if state.exists():
        progress = torch.load(state, weights_only=True)["progress"][0]
    else:
        progress = read_checkpoint(str(path))["progress"] if path.exists() else {"episodes": 0, "finished": False}
    return {"episodes": progress["episodes"], "finished": progress["finished"], "results": (run_dir / "results.json").exists(),
            "temp_files": sorted(p.name for p in run_dir.glob(".tmp-*"))}


def _landed(seen: list, before: dict, after: dict) -> str:
    if not seen:
        return "start-up (imports, config), before training"
    last = seen[-1]
    if last[0] in ("start", "half"):
        return f"inside a checkpoint write ({'half written' if last[0] == 'half' else 'just begun'}), at {after['episodes']} episodes on disk"
    if after["finished"]:
        return "grading, after the last checkpoint"
    return f"training, {after['episodes']} episodes on disk (the run had {before['episodes']} when started)"


def _filled(state, length=None):
    """A state with every replay storage cut to its filled rows: the rows past a
    ``LazyTensorStorage``'s length are allocated, never written, and hold whatever
    memory they were given, in the killed run as in the unkilled one."""
    if isinstance(state, dict):
        length = state.get("_len", length) if isinstance(state.get("_len"), int) else length
        return {k: _filled(v, length) for k, v in state.items()}
    if isinstance(state, torch.Tensor) and length is not None and state.ndim and state.shape[0] > length:
        return state[:length]
    return state


def _assert_tensors_equal(a, b, where: str):
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_tensors_equal(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_tensors_equal(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("trainer", ["population", "collector"])
def test_a_run_killed_at_five_random_points_resumes_to_the_unkilled_result(tmp_path, trainer, fork_server):
    """SIGKILL a tiny DQN run at 5 seeded random points (a random number of checkpoint writes in,
    then inside the next write or a random time later), resume each time with the same command;
    the result is the unkilled run's: networks, learner state, counters and grade. With either
    trainer: a one-member population (its state in population.pt) or the collector's run."""
    import json
    import random

    from dogsheep_marl.training.checkpoint import read_checkpoint

    start = time.perf_counter()
    ref_dir, run_dir = tmp_path / "unkilled", tmp_path / "killed"
    ref_dir.mkdir()
    run_dir.mkdir()
    ref_seen, code = _run_and_kill(fork_server, ref_dir, tmp_path / "unkilled.log", trigger=("never",), delay=0,
                                   trainer=trainer)
    assert code == 0, (tmp_path / "unkilled.log").read_text()[-3000:]
    ref_writes = sum(e[0] == "done" for e in ref_seen)
    assert ref_writes >= 8 and not _on_disk(ref_dir)["temp_files"]
    rng = random.Random(20261216)
    kinds = ["inside", "inside", "after", "after", "after"]
    rng.shuffle(kinds)
    landings = []
    for attempt, kind in enumerate(kinds):
        before = _on_disk(run_dir)
        left = max(1, round((KILL_EPISODES - before["episodes"]) / KILL_EPISODES * ref_writes))  # writes still to come
        writes = rng.randint(0, min(2, left - 1))  # complete writes before the event
        if kind == "inside":
            trigger, delay = ("half", str(writes + 1)), 0.0
        else:
            trigger, delay = (("done", str(writes)) if writes else ("training",)), rng.uniform(0.0, 0.4)
        seen, code = _run_and_kill(fork_server, run_dir, tmp_path / "killed.log", trigger, delay, trainer)
        after = _on_disk(run_dir)
        assert code == -9, f"attempt {attempt}: the run ended (exit {code}) before its kill ({trigger}, {delay:.2f} s)"
        landings.append({"attempt": attempt, "plan": f"{kind}: {writes} write(s) in, then "
                                                      + ("inside the next" if kind == "inside" else f"{delay:.2f} s later"),
                         "landed": _landed(seen, before, after), **after})
        assert after["episodes"] >= before["episodes"]  # a kill never loses a finished checkpoint
    for entry in landings:
        print(entry)
    final_seen, code = _run_and_kill(fork_server, run_dir, tmp_path / "killed.log", trigger=("never",), delay=0,
                                     trainer=trainer)
    assert code == 0, (tmp_path / "killed.log").read_text()[-3000:]
    ref = json.loads((ref_dir / "results.json").read_text())
    got = json.loads((run_dir / "results.json").read_text())
    assert {k: got[k] for k in DECIDED} == {k: ref[k] for k in DECIDED}
    a, b = read_checkpoint(str(run_dir / "checkpoint.pt")), read_checkpoint(str(ref_dir / "checkpoint.pt"))
    # A population's member checkpoint holds its final policy and progress (its learner state
    # lived in population.pt, removed once every member is graded).
    for key in ("policy", "learning", "explore_generator", "rng", "env") if trainer == "collector" else ("policy",):
        _assert_tensors_equal(_filled(a[key]), _filled(b[key]), key)
    _assert_tensors_equal({k: v for k, v in a["progress"].items() if k != "wall_seconds"},
                          {k: v for k, v in b["progress"].items() if k != "wall_seconds"}, "progress")
    assert any("inside a checkpoint write" in entry["landed"] for entry in landings)
    # Nothing half-written is left behind: a write cut short leaves its temporary file, and the
    # next write of the same file (the resumed run's checkpoints) removes it.
    leftovers = {p.name for p in run_dir.iterdir()} - {p.name for p in ref_dir.iterdir()}
    assert not leftovers, leftovers
    print(f"unkilled run, 5 kills and the resumed run: {time.perf_counter() - start:.0f} s "
          f"(unkilled run: {ref_writes} checkpoint writes); left behind: {sorted(leftovers)}")


# -- self-play on the population trainer resumes after a kill ------------------------------------
SELFPLAY_KILL_RUN = ["logger=none", "logger.progress_bar=false", "env.speed_ratio=5", "env.dog_speed=32",
                     "model.hidden=[16,16]", "dog_model.hidden=[16,16]", "model.learning_starts=50",
                     "dog_model.learning_starts=50", "budget.train_episodes=40", "budget.eval_every=40",
                     "budget.eval_episodes=100", "budget.periodic_eval_episodes=30", "budget.checkpoint_every=8",
                     "budget.resolution_error=false", "selfplay.pool_every=10", "selfplay.opponent_every=5",
                     "selfplay.pool_probability=0.5", "selfplay.sheep_selection=least_exploitable",
                     "model.updates_per_frame=0.2", "dog_model.updates_per_frame=0.5"]
# The kills land after the first state write and 0.4 s after the next (every 8 episodes, by episode 24
# here), before any grading; the resumed run then grades and chooses the final sheep at episode 40.
SELFPLAY_DECIDED = ("train_episodes", "train_frames", "train_escape_rate", "dog", "sheep", "learning_curve", "exploitability")


def _selfplay_child(context, run_dir: Path, log: Path, *extra: str):
    from dogsheep_marl.resources import train_script

    argv = [train_script("selfplay"), f"run_dir={run_dir}", *SELFPLAY_KILL_RUN, *extra]
    return forked.Child(context, forked.RUN_SCRIPT, argv, run_dir.parent, log, stdout=False)


# The DQN pair, and a DDPG dog (its actor, critic, targets and noise stream) against the fixed
# ±π/4 sheep, whose two-action DP keeps the gradings cheap.
SELFPLAY_KILL_PAIRS = {"dqn pair": [], "ddpg dog": ["model=dqn_a", "dog_model=ddpg", "dog_model.actor_hidden=[16,16]"]}


@pytest.mark.parametrize("pair", list(SELFPLAY_KILL_PAIRS))
def test_a_selfplay_population_killed_twice_resumes_to_the_unkilled_result(tmp_path, fork_server, pair):
    """SIGKILLed twice, each time some time after a state write, and resumed with
    ``resume=true``, a self-play run ends with the unkilled run's grades, counts, curve and
    exploitabilities: both learners, their memories and Adam states, the pools, the roles,
    every random stream and the games in progress are in its ``population.pt``."""
    import signal

    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    pair = SELFPLAY_KILL_PAIRS[pair]
    unkilled = _selfplay_child(fork_server, ref_dir, tmp_path / "ref.log", *pair)
    assert unkilled.wait(timeout=600) == 0, (tmp_path / "ref.log").read_text()[-3000:]
    state = run_dir / "population.pt"
    for delay in (0.0, 0.4):
        proc = _selfplay_child(fork_server, run_dir, tmp_path / "killed.log", "resume=true", *pair)
        before = state.stat().st_mtime_ns if state.exists() else None
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:  # the next state write
            if state.exists() and state.stat().st_mtime_ns != before:
                break
            time.sleep(0.02)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=60) == -signal.SIGKILL, "the run ended before its kill"
        assert state.exists()
    final = _selfplay_child(fork_server, run_dir, tmp_path / "killed.log", "resume=true", *pair)
    assert final.wait(timeout=600) == 0, (tmp_path / "killed.log").read_text()[-3000:]
    ref = json.loads((ref_dir / "results.json").read_text())
    got = json.loads((run_dir / "results.json").read_text())

    def decided(results):
        out = {k: results[k] for k in SELFPLAY_DECIDED}
        for side in ("dog", "sheep"):  # what it checks is every number of the grades, not the timings
            out[side] = {k: v for k, v in out[side].items() if "seconds" not in k}
        return out

    assert decided(got) == decided(ref)
    assert not state.exists()  # removed once every member is graded
