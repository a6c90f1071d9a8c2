"""Run the training multirun as a child process group that ends when the reproduction does.

The multirun (``train/population.py --multirun``) starts its own workers (joblib's
loky processes, or submitit's); a signal to ``train/reproduce.py`` alone reaches
none of them, and they went on training after it was killed. So the multirun is
started in a new session (``start_new_session``: its own process group, which
its workers join; loky does not leave it), and a SIGTERM or SIGINT to the
reproduction ends the whole group: SIGTERM first, SIGKILL after
:data:`GRACE_SECONDS` for what is left. Training is kill-safe, so the same command
resumes. A terminal's Ctrl-C reaches only the reproduction (the group is in
another session), which ends the group the same way.

While the multirun runs, its output is read through a pipe and printed line by
line with the progress lines (:mod:`.progress`), so a progress bar stays whole.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading

GRACE_SECONDS = 5.0  # between SIGTERM and SIGKILL to the multirun's process group
POLL_SECONDS = 2.0  # how often the run directories are looked at


class Stopped(Exception):
    """The reproduction was sent ``signum`` (SIGTERM or SIGINT); its training was ended."""

    def __init__(self, signum: int):
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


def _stop(signum, frame):
    raise Stopped(signum)


def end_group(proc: subprocess.Popen, grace: float = GRACE_SECONDS) -> None:
    """End the process group ``proc`` leads: SIGTERM, then SIGKILL to whatever is left after ``grace`` s."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the workers may outlive their parent
    except ProcessLookupError:
        pass
    proc.wait()


def run(cmd: list[str], printer, poll: float = POLL_SECONDS) -> int:
    """Run ``cmd`` as its own process group, echoing its output through ``printer.write`` and
    calling ``printer.update()`` every ``poll`` s and once at the end; returns its exit status.
    A SIGTERM or SIGINT meanwhile ends the group and raises :class:`Stopped`."""
    main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)} if main else {}
    proc = None
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                start_new_session=True)
        echo = threading.Thread(target=lambda: [printer.write(line.rstrip("\n")) for line in proc.stdout], daemon=True)
        echo.start()
        while True:
            try:
                proc.wait(timeout=poll)
                break
            except subprocess.TimeoutExpired:
                printer.update()
        echo.join()
        printer.update()
        return proc.returncode
    except KeyboardInterrupt:
        raise Stopped(signal.SIGINT) from None
    finally:
        if proc is not None and proc.poll() is None:
            for s in previous:  # a second signal must not cut the ending short
                signal.signal(s, signal.SIG_IGN)
            end_group(proc)
        for s, handler in previous.items():
            signal.signal(s, handler)
