"""Each step's state file (`<out>/.stages/<step>.json`), and the lock that keeps two runs of
one recipe out of one results folder.

A state file holds the step's status (running, done, failed, stopped, waiting, incomplete, or
forced: --force or --rerun asked for it to run afresh),
what it was (its spec: kind, variant, overrides, options, fields), the command it ran, when it
started and finished, its exit code and its error line. It is written whole to a temporary
file and renamed, so a run killed at any point leaves the old state or the new one. A step
whose file still says running was cut short (the runner was killed)."""

from __future__ import annotations

import fcntl
import json
import os
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime
from typing import Iterator, Optional

from modpack.recipes.layout import Layout
from modpack.recipes.recipe import RecipeError

STATUSES = ("running", "done", "failed", "stopped", "waiting", "incomplete", "forced")


def now() -> str:
    return datetime.now().astimezone().isoformat(timespec="milliseconds")


def when(stamp: Optional[str]) -> Optional[datetime]:
    try:
        return datetime.fromisoformat(stamp) if stamp else None
    except ValueError:
        return None


@dataclass
class State:
    id: str
    status: str
    spec: dict = field(default_factory=dict)
    command: Optional[str] = None  # as shown: modpack record ...
    started: Optional[str] = None  # ISO 8601, ms
    finished: Optional[str] = None
    exit_code: Optional[int] = None
    error: Optional[str] = None  # the stage's last error line, or why it stopped
    pid: Optional[int] = None  # of the runner that ran it


def read(layout: Layout, step_id: str) -> Optional[State]:
    """The step's state, or None when it never ran (or its file is unreadable: then it runs)."""
    try:
        data = json.loads(layout.state(step_id).read_text())
        state = State(**{k: data[k] for k in State.__dataclass_fields__ if k in data})
    except (OSError, ValueError, TypeError, KeyError):
        return None
    return state if state.status in STATUSES else None


def write(layout: Layout, state: State) -> None:
    path = layout.state(state.id)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(asdict(state), indent=2) + "\n")
    os.replace(tmp, path)


@contextmanager
def locked(layout: Layout) -> Iterator[None]:
    """Hold the results folder for this run; another run of it is one line. The kernel drops
    the lock when the process ends, however it ends (its stage commands do not inherit it)."""
    layout.stages.mkdir(parents=True, exist_ok=True)
    fd = os.open(layout.lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise RecipeError(f"another modpack run (pid {holder}) is using {layout.out}; wait for it or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
