"""Shared fixtures: every test writes its caches into a temporary folder, never into ``$HOME``."""

from __future__ import annotations

import os

import pytest

from dogsheep_marl.analysis import oracle, oracle_cache


@pytest.fixture(scope="session")
def session_cache_dir(tmp_path_factory):
    """The oracle cache shared by the whole test session (one folder, so a
    table solved by one test is read back by the next). Under pytest-xdist
    (``-n``, the default: ``pyproject.toml``) the workers share it too: it sits in
    the folder above their own temporary folders, and the cache writes each
    table atomically (``oracle_cache.store``), so a worker reads a whole table or
    none and solves it itself."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = tmp_path_factory.getbasetemp().parent / "dogsheep-cache"
        shared.mkdir(exist_ok=True)
        return shared
    return tmp_path_factory.mktemp("dogsheep-cache")


@pytest.fixture(autouse=True)
def caches_in_tmp(session_cache_dir, monkeypatch):
    """``$DOGSHEEP_CACHE_DIR`` (the oracle cache, the project's only cache under
    ``~/.cache``) points into the session's temporary folder, and the limits
    that a user's environment may set are back at their defaults; SB3's log
    folder (``$SB3_LOGDIR``) is there too. A test module
    may point the cache elsewhere (``tests/test_oracle.py`` gives each test its own)."""
    monkeypatch.setenv(oracle_cache.ENV_VAR, str(session_cache_dir / "oracle"))
    # Stable-Baselines3 makes a log folder for every learn() (tests/test_adapters.py); here, not in the system's /tmp.
    monkeypatch.setenv("SB3_LOGDIR", str(session_cache_dir / "sb3-logs"))
    for name in (oracle_cache.MAX_MB_ENV, oracle.MAX_MB_ENV, oracle.MAX_SECONDS_ENV):
        monkeypatch.delenv(name, raising=False)
    return session_cache_dir


@pytest.fixture(scope="session")
def fork_server():
    """The fork server that the tests' training processes are forked from (tests/forked.py),
    ended with the session."""
    import forked

    context = forked.server()
    yield context
    forked.stop_server()
