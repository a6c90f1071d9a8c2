"""Training processes for the tests that kill, pause or refuse real runs (tests/test_faults.py,
tests/test_runlock.py), started without paying the interpreter's imports each time.

A fresh interpreter spends seconds (about 6 s of CPU) importing torch, TorchRL and Hydra before
it trains a step, and those tests start over twenty runs. Each run here is still a process of
its own, signalled, killed and resumed for real, but it is forked from a fork server that has
imported the training stack once: multiprocessing's ``"forkserver"``, a clean interpreter that
ran nothing else (not this pytest process, whose state a plain fork would copy). The child then
does what ``python -c CODE ARGS...`` would: ``sys.argv`` is ``["-c", *ARGS]``, its working folder,
environment (this process's, at the start) and standard streams are its own, and ``CODE`` runs as
``__main__``; the training scripts run by ``runpy``, the path ``dogsheep train`` takes. It ends
as an interpreter does (``atexit`` handlers run: a run's lock file goes) and its exit status
reads as :class:`subprocess.Popen`'s (``-9``: SIGKILL).
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import threading
from pathlib import Path

PRELOAD = ["hydra", "dogsheep_marl.training.loop", "dogsheep_marl.training.population",
           "dogsheep_marl.training.run_loop", "dogsheep_marl.training.checkpoint", "dogsheep_marl.training.selfplay"]

# ``python SCRIPT ARGS...``, for CODE: the script by runpy, as ``python`` (and ``dogsheep train``) runs it.
RUN_SCRIPT = "import runpy, sys\nsys.argv = sys.argv[1:]\nrunpy.run_path(sys.argv[0], run_name='__main__')\n"

_BOOT = r'''
import atexit, os, sys
os.environ.clear()
os.environ.update(spec["env"])
os.chdir(spec["cwd"])
for fd, end, path, flags in ((0, stdin, os.devnull, os.O_RDONLY), (1, stdout, os.devnull, os.O_WRONLY),
                             (2, None, spec["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND)):
    opened = end.fileno() if end is not None else os.open(path, flags)
    os.dup2(opened, fd)
    if end is None:
        os.close(opened)
for end in (stdin, stdout):
    if end is not None:
        end.close()
sys.stdin = open(0, encoding="utf-8", closefd=False)  # multiprocessing gave the child its own, on /dev/null
sys.argv = list(spec["argv"])
try:
    exec(compile(spec["code"], "<string>", "exec"), {"__name__": "__main__"})
finally:
    sys.stdout.flush()
    atexit._run_exitfuncs()
'''


def server():
    """The fork server's context (started with the first child)."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    return context


def stop_server() -> None:
    """End the fork server (it holds the imported stack's memory); a later child starts another."""
    from multiprocessing import forkserver

    stop = getattr(forkserver._forkserver, "_stop", None)
    if stop is not None:
        stop()


class Child:
    """``python -c code *argv`` in ``cwd``, forked from ``context``'s server: stderr appended to
    ``log``; with ``stdout=True`` its output readable as the text stream ``stdout`` (else dropped),
    with ``stdin=True`` its input writable as ``stdin`` (else empty); ``pid``, ``poll``, ``wait``,
    ``communicate``, ``send_signal`` and ``kill`` as :class:`subprocess.Popen`'s."""

    def __init__(self, context, code: str, argv, cwd: Path, log: Path, stdout: bool = True, stdin: bool = False):
        out_r, out_w = context.Pipe(duplex=False) if stdout else (None, None)
        in_r, in_w = context.Pipe(duplex=False) if stdin else (None, None)
        spec = {"code": code, "argv": ["-c", *map(str, argv)], "cwd": str(cwd), "log": str(log),
                "env": dict(os.environ)}
        self._process = context.Process(target=exec, args=(_BOOT, {"spec": spec, "stdin": in_r, "stdout": out_w}),
                                        daemon=True)
        self._process.start()
        self.pid = self._process.pid
        self.stdout = self.stdin = None
        if stdout:  # the child's copy of each pipe end is then the only one: its death is the stream's end
            out_w.close()
            self.stdout = os.fdopen(os.dup(out_r.fileno()), "r")
            out_r.close()
        if stdin:
            in_r.close()
            self.stdin = os.fdopen(os.dup(in_w.fileno()), "w")
            in_w.close()

    @property
    def returncode(self):
        return self._process.exitcode

    def poll(self):
        return self._process.exitcode

    def wait(self, timeout=None):
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(f"forked child {self.pid}", timeout)
        return self._process.exitcode

    def communicate(self, input: str | None = None, timeout=None):
        """Write ``input``, close the input, read the output to its end and wait: ``(output, None)``."""
        if self.stdin is not None:
            try:
                if input:
                    self.stdin.write(input)
                self.stdin.close()
            except BrokenPipeError:  # it has ended already
                pass
        output = []
        if self.stdout is not None:
            reader = threading.Thread(target=lambda: output.append(self.stdout.read()), daemon=True)
            reader.start()
            reader.join(timeout)
            if reader.is_alive():
                raise subprocess.TimeoutExpired(f"forked child {self.pid}", timeout)
        self.wait(timeout)
        return ("".join(output) if self.stdout is not None else None), None

    def send_signal(self, sig) -> None:
        os.kill(self.pid, sig)

    def kill(self) -> None:
        self._process.kill()
