"""A watcher that takes a starved thread out of SCHED_IDLE.

A thread at SCHED_IDLE gets only CPU time nothing else wants. On a host with no idle time it
gets none, not even the moment it would need to notice that and leave SCHED_IDLE itself: a
camera renderer that went idle while its frames came on time then drew no frame for up to
5 s under a loaded test run, and deploy's observations went stale.

So a thread that enters SCHED_IDLE gets a watcher: a small process in the normal class that
sleeps on a pipe. The thread writes a byte to it on each loop iteration (`beat`); when none
comes for `starved_after` s, the watcher moves the thread to SCHED_BATCH (a fair share). The
thread decides itself when to go back (see sim/physics/renderer.py). The watcher exits when
the pipe closes, with its owner's exit or kill; it runs in a process group of its own, so a
Ctrl-C or a SIGTERM to the run's group (its owner's to handle) never reaches it.

    python -m modpack.runtime.idle_rescue FD TID STARVED_AFTER_S
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import threading

STARVED_AFTER_S = 0.25  # s without a beat before the watcher moves the thread to SCHED_BATCH


class IdleRescue:
    """The watcher of the calling thread (the one that enters SCHED_IDLE)."""

    def __init__(self, starved_after: float = STARVED_AFTER_S):
        read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)
        tid = threading.get_native_id()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "modpack.runtime.idle_rescue", str(read_fd), str(tid), str(starved_after)],
            pass_fds=(read_fd,), stdin=subprocess.DEVNULL, close_fds=True,
            process_group=0)  # a group of its own: a Ctrl-C or SIGTERM to the run's group is its owner's to handle
        os.close(read_fd)

    def beat(self) -> None:
        """The thread is running. A full pipe (a watcher that lags) loses nothing that matters."""
        try:
            os.write(self._write_fd, b"\0")
        except OSError:  # BlockingIOError when full, BrokenPipeError once the watcher is gone
            pass

    def close(self) -> None:
        try:
            os.close(self._write_fd)
        except OSError:
            return
        try:
            self._proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()


def watch(read_fd: int, tid: int, starved_after: float) -> int:
    """Until the pipe closes: a thread at SCHED_IDLE that has not beaten for `starved_after` s
    is moved to SCHED_BATCH; 0 when done. The watcher itself runs in the normal class (it
    inherits its starter's, SCHED_BATCH, which waits on a wake-up)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    while True:
        ready, _, _ = select.select([read_fd], [], [], starved_after)
        if ready:
            try:
                if not os.read(read_fd, 4096):
                    return 0  # the owner closed the pipe or exited
            except OSError:
                return 0
            continue
        try:
            if os.sched_getscheduler(tid) == os.SCHED_IDLE:
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
        except OSError:  # the thread is gone
            return 0


if __name__ == "__main__":
    raise SystemExit(watch(int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])))
