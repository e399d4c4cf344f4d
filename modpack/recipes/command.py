"""One step's command as a child process: `python -P -m modpack.cli.main <stage> <overrides>`
with the runner's environment, the same modpack package, and the terminal.

The child's stdin is the runner's, and its stdout a pseudo-terminal when the runner's is a
terminal (so its live view and keys work as when it is typed); both its outputs pass through
the runner as they come, so that its last error line can be named when it fails, and into
the step's log (stderr, and stdout where it is no terminal: a live view's redraws would fill
it). The child gets SIGTERM if the runner dies (a killed runner leaves no recorder writing
on), and a SIGTERM to the runner is passed on to it; Ctrl-C reaches both from the terminal,
and the runner waits for the child to stop."""

from __future__ import annotations

import codecs
import os
import re
import selectors
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import modpack

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def program() -> list[str]:
    """The `modpack` the runner is: this interpreter on this package's CLI (-P: the current
    folder does not go first on the path, so no other checkout's modpack is picked up)."""
    return [sys.executable, "-P", "-m", "modpack.cli.main"]


def shown(words: list[str]) -> str:
    return shlex.join(["modpack", *words])


def environment() -> dict[str, str]:
    """The runner's environment, with the folder this modpack was imported from first on
    PYTHONPATH when it is a source checkout (so the child imports the same package)."""
    env = dict(os.environ)
    root = Path(modpack.__file__).resolve().parent.parent
    if {"site-packages", "dist-packages"} & set(root.parts):
        return env
    rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != root]
    env["PYTHONPATH"] = os.pathsep.join([str(root), *rest])
    return env


def _child_environment() -> dict[str, str]:
    return {**environment(), DIE_WITH: str(os.getpid())}


#: the runner's pid, for the child to ask for SIGTERM when the runner dies (modpack.cli.main).
#: Not a preexec_fn: Python code between fork and exec deadlocks in a process with threads
#: (found: every step hung in a futex when the runner ran inside a test process with zenoh's).
DIE_WITH = "MODPACK_DIE_WITH"


@dataclass
class Outcome:
    code: int
    error: Optional[str]  # its last error line ("error: ..." or a supervisor's "FAILED ..."), else its last stderr line
    interrupted: bool  # Ctrl-C or SIGTERM came while it ran


ERROR_LINE = re.compile(r"^(error:|FAILED\b)")
QUIET_AFTER_EXIT = 2.0  # s: a stage's processes that still hold its output after it exited are not waited for


class _Stream:
    """One output of the child: passed through to ours, into the log, scanned line by line."""

    def __init__(self, fd: int, target, log_file, name: str):
        self.fd, self.target, self.log_file, self.name = fd, target, log_file, name
        self.decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        self.partial = ""

    def feed(self, data: bytes, seen: "list[Optional[str]]") -> None:
        text = self.decoder.decode(data)
        self.target.write(text)
        self.target.flush()
        if self.log_file is not None:
            self.log_file.write(text)
        lines = (self.partial + text).split("\n")
        self.partial = lines.pop()
        for raw in lines:
            line = ANSI.sub("", raw).replace("\r", "").strip()
            if ERROR_LINE.match(line):
                seen[0] = line
            elif line and self.name == "stderr":
                seen[1] = line


def _pty_for(out) -> Optional[tuple[int, int]]:
    """A pseudo-terminal for the child's stdout when ours is a terminal (its live view and
    colours stay on while we read what it prints), sized as ours; None otherwise."""
    try:
        if not out.isatty():
            return None
        import fcntl
        import pty
        import termios

        master, slave = pty.openpty()
        size = fcntl.ioctl(out.fileno(), termios.TIOCGWINSZ, b"\0" * 8)
        fcntl.ioctl(slave, termios.TIOCSWINSZ, size)
        return master, slave
    except (OSError, ValueError, AttributeError):
        return None


def run(words: list[str], log: Path, on_start: Callable[[int], None] = lambda pid: None) -> Outcome:
    log.parent.mkdir(parents=True, exist_ok=True)
    stopped = {"flag": False}
    seen: list[Optional[str]] = [None, None]  # last error line, last stderr line
    terminal = _pty_for(sys.stdout)
    with open(log, "w") as log_file:
        proc = subprocess.Popen([*program(), *words], stdout=terminal[1] if terminal else subprocess.PIPE,
                                stderr=subprocess.PIPE, env=_child_environment())
        if terminal:
            os.close(terminal[1])
        streams = [_Stream(terminal[0] if terminal else proc.stdout.fileno(), sys.stdout,
                           None if terminal else log_file, "stdout"),
                   _Stream(proc.stderr.fileno(), sys.stderr, log_file, "stderr")]

        def on_term(signum, frame) -> None:
            stopped["flag"] = True
            proc.send_signal(signal.SIGTERM)

        previous = signal.signal(signal.SIGTERM, on_term)
        try:
            on_start(proc.pid)
            _pass_through(proc, streams, seen, stopped)
            while True:
                try:
                    code = proc.wait()
                    break
                except KeyboardInterrupt:  # the child has it too (one process group): wait for it
                    stopped["flag"] = True
        finally:
            signal.signal(signal.SIGTERM, previous)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()
            if terminal:
                os.close(terminal[0])
    return Outcome(code, seen[0] or seen[1], stopped["flag"])


def _pass_through(proc: subprocess.Popen, streams: list[_Stream], seen: list, stopped: dict) -> None:
    """Copy the child's outputs to ours until both end, or until they are quiet for a while
    after it exited (a process it started may hold them open as it stops)."""
    selector = selectors.DefaultSelector()
    for stream in streams:
        selector.register(stream.fd, selectors.EVENT_READ, stream)
    quiet_since = None
    while selector.get_map():
        try:
            events = selector.select(timeout=0.5)
            for key, _ in events:
                try:
                    data = os.read(key.fd, 65536)
                except OSError:  # a pseudo-terminal whose other end is closed: EIO
                    data = b""
                if data:
                    key.data.feed(data, seen)
                else:
                    selector.unregister(key.fd)
            if events or proc.poll() is None:
                quiet_since = None
            elif quiet_since is None:
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since > QUIET_AFTER_EXIT:
                break
        except KeyboardInterrupt:  # the child has it too: go on passing its output through
            stopped["flag"] = True
    selector.close()
