"""One writer per run directory: a lock that a second process is refused at once.

Two runs given the same ``run_dir`` would otherwise both train to the end and
overwrite each other's checkpoint and ``results.json`` without a word. So every
run, population and sweep member holds an exclusive :func:`fcntl.flock` on
``<run_dir>/.lock`` (:data:`LOCK_FILE`) while it writes there, and a second
process that asks for the same directory gets a :class:`RunDirBusy` (a
:class:`~dogsheep_marl.errors.ConfigError`, so the entry scripts print one line,
``error: ...``) naming the directory and the holder: its pid, host, command line
and since when.

Where it is taken: :func:`dogsheep_marl.training.run_base.prepare_run_dir`, which
every trainer calls for each of its run directories before it reads or writes
anything there (a run, each member of a population, each self-play run). The
sweep (:mod:`dogsheep_marl.report.sweep`) needs nothing of its own: its Hydra
joblib/submitit workers are separate processes that train populations, and each
locks its members' run directories through ``prepare_run_dir``; two sweeps over
the same runs folder thus collide at the first member they share.

Why ``flock`` and what the file's text is for: the kernel drops a ``flock`` when
the last descriptor of its open file goes, so a killed process (SIGKILL, OOM, a
lost node) never leaves a lock behind and its run can be resumed at once. The
text in the file (``pid``, ``host``, ``since``, ``command``) is only what the
refusal message quotes; it is read only while the lock is held by someone else,
and a file whose lock is free is taken over whatever it says (a killed run's
file keeps its dead holder's text until then). A cleanly exiting process
removes its lock files, so a finished run's directory holds only its outputs.

Within one process the lock is re-entrant: acquiring a directory the process
already holds (a population's member directories, the population's state
directory when it is a member's, a run prepared twice) only counts. It is held
until :func:`release` (or the end of a :func:`held` block) has balanced every
:func:`acquire`, or until the process ends; ``prepare_run_dir``'s acquisitions
are never released, so a trainer holds its directories for the life of its
process. A forked child (a multiprocessing worker) does not inherit the parent's
locks: it closes their descriptors, so a parent killed while a worker lives on
still frees its run directories.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import fcntl
import os
import shlex
import socket
import sys
import threading
import time
from datetime import datetime, timezone

from .atomic import process_alive
from .errors import ConfigError

LOCK_FILE = ".lock"
"""The lock's file name in a run directory (a dot file: never a run output)."""

_COMMAND_CHARS = 300  # of the holder's command line, in the refusal message


class RunDirBusy(ConfigError):
    """A run directory locked by another live process (the message names it and the holder)."""


class _Held:
    __slots__ = ("fd", "count", "path", "key")

    def __init__(self, fd: int, path: str, key: tuple[int, int]):
        self.fd, self.count, self.path, self.key = fd, 1, path, key


_held: dict[tuple[int, int], _Held] = {}  # (st_dev, st_ino) of the lock file -> this process's hold
_guard = threading.RLock()


def lock_path(run_dir: str | os.PathLike) -> str:
    """The lock file of ``run_dir``."""
    return os.path.join(os.path.abspath(os.fspath(run_dir)), LOCK_FILE)


def _key(st: os.stat_result) -> tuple[int, int]:
    return st.st_dev, st.st_ino


def _holder_text() -> str:
    command = shlex.join([sys.executable, *sys.argv]) if sys.argv and sys.argv[0] else sys.executable
    since = datetime.now(timezone.utc).isoformat(timespec="seconds")
    return (f"pid: {os.getpid()}\nhost: {socket.gethostname()}\nsince: {since}\n"
            f"epoch: {time.time():.3f}\ncommand: {command}\n")


def _parse(text: str) -> dict:
    fields = {}
    for line in text.splitlines():
        key, sep, value = line.partition(": ")
        if sep:
            fields[key.strip()] = value
    return fields


def _read_holder(fd: int) -> dict:
    """The holder's text, read through our own descriptor. A holder writes it
    just after it takes the lock, so an empty file is read again briefly."""
    deadline = time.monotonic() + 0.5
    while True:
        text = os.pread(fd, 65536, 0).decode("utf-8", "replace")
        fields = _parse(text)
        if "pid" in fields or time.monotonic() > deadline:
            return fields
        time.sleep(0.02)


def _describe(fields: dict) -> str:
    """The holder as the refusal message names it."""
    if "pid" not in fields:
        return "another process (it has not written its details)"
    pid, host = fields["pid"], fields.get("host", "?")
    here = host == socket.gethostname()
    who = f"pid {pid}" + ("" if here else f" on host {host}")
    if here and pid.isdigit() and not process_alive(int(pid)):
        who += " (no longer running: a process it started still holds the lock)"
    since = fields.get("since", "?")
    with contextlib.suppress(KeyError, ValueError):
        since += f" ({max(0.0, time.time() - float(fields['epoch'])):.0f} s ago)"
    command = fields.get("command", "?")
    if len(command) > _COMMAND_CHARS:
        command = command[:_COMMAND_CHARS] + " ..."
    return f"{who}, since {since}, command: {command}"


def acquire(run_dir: str | os.PathLike) -> None:
    """Hold ``run_dir``'s lock (creating the directory and its lock file), or
    raise :class:`RunDirBusy` at once if another process holds it. Re-entrant:
    a directory this process holds already is counted, never refused."""
    directory = os.path.abspath(os.fspath(run_dir))
    path = os.path.join(directory, LOCK_FILE)
    os.makedirs(directory, exist_ok=True)
    with _guard:
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            key = _key(os.fstat(fd))
            mine = _held.get(key)
            if mine is not None:  # the same lock file, however it was named
                os.close(fd)
                mine.count += 1
                return
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise
                fields = _read_holder(fd)
                os.close(fd)
                raise RunDirBusy(f"run_dir {directory!r} is in use by another run: {_describe(fields)}; "
                                 "wait for it to end or stop it (a killed run is resumed with resume=true), "
                                 "or use another run_dir") from None
            # A holder releasing the lock removes the file; if it did so between our
            # open and our flock, we hold a lock on a file no one else can see: again.
            try:
                current = _key(os.stat(path))
            except FileNotFoundError:
                current = None
            if current != key:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, _holder_text().encode(), 0)
            _held[key] = _Held(fd, path, key)
            return


def _find(run_dir) -> _Held | None:
    path = lock_path(run_dir)
    with contextlib.suppress(OSError):
        found = _held.get(_key(os.stat(path)))
        if found is not None:
            return found
    return next((h for h in _held.values() if h.path == path), None)


def _drop(hold: _Held) -> None:
    """Give the lock up: remove the file while still holding it (so that no one
    takes a lock on a file about to vanish; :func:`acquire` checks), then close."""
    del _held[hold.key]
    with contextlib.suppress(OSError):
        if _key(os.stat(hold.path)) == hold.key:
            os.unlink(hold.path)
    os.close(hold.fd)


def release(run_dir: str | os.PathLike) -> None:
    """Balance one :func:`acquire` of ``run_dir``; the last one frees the directory
    (and removes its lock file). Releasing a directory not held is a no-op."""
    with _guard:
        hold = _find(run_dir)
        if hold is not None:
            hold.count -= 1
            if hold.count <= 0:
                _drop(hold)


def holds(run_dir: str | os.PathLike) -> bool:
    """Whether this process holds ``run_dir``'s lock."""
    with _guard:
        return _find(run_dir) is not None


@contextlib.contextmanager
def held(run_dir: str | os.PathLike):
    """``with held(run_dir): ...``: :func:`acquire` for the block, :func:`release` after it."""
    acquire(run_dir)
    try:
        yield
    finally:
        release(run_dir)


@atexit.register
def _release_all() -> None:
    """A process ending normally removes its lock files (a killed one leaves them;
    their locks are free all the same)."""
    with _guard:
        for hold in list(_held.values()):
            _drop(hold)


def _forget_in_child() -> None:
    """After ``fork``: the child holds none of its parent's locks. Closing the
    inherited descriptors keeps a lock from outliving its holder in a worker."""
    global _guard
    _guard = threading.RLock()  # a thread of the parent may have held it at the fork
    for hold in _held.values():
        with contextlib.suppress(OSError):
            os.close(hold.fd)
    _held.clear()


os.register_at_fork(after_in_child=_forget_in_child)
