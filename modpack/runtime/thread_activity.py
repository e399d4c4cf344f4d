"""Is a process's work getting on? Its working threads' time on a CPU and waiting for one.

A writer closing an episode on a loaded host can go many seconds without finishing a zarr
write: its threads run, or wait in the run queue behind every other process (a CI run: 10.6 s
without one, with a CPU-bound process and a second test run beside it), and it may not get
the CPU to say so. A writer that hangs (stopped, blocked in a call that never returns, a lock
that never comes) does neither. Linux's schedstat tells the two apart from outside the
process: per thread, the time it ran and the time it was runnable but waited. The watching
process reads them of the threads the worker names as its working ones (not its status
thread, nor the bus's, which keep running whatever the work does).
"""

from __future__ import annotations

import threading
from typing import Iterable, Optional

#: threads of a writer process that do its writing: the loop, zarr's event loop and its pool
WORK_THREAD_NAMES = ("MainThread", "zarr_io")
WORK_THREAD_PREFIXES = ("zarr_pool",)


def work_threads(names: Iterable[str] = WORK_THREAD_NAMES, prefixes: Iterable[str] = WORK_THREAD_PREFIXES) -> list[int]:
    """Native ids of this process's threads named `names` or starting with `prefixes`."""
    names, prefixes = set(names), tuple(prefixes)
    return sorted(t.native_id for t in threading.enumerate()
                  if t.native_id is not None and (t.name in names or t.name.startswith(prefixes)))


def thread_activity(pid: int, tids: Iterable[int]) -> Optional[float]:
    """Seconds the threads `tids` of process `pid` have run or waited to run, summed; None where
    none of them can be read (another machine's process, a process gone, no schedstat)."""
    total, found = 0, False
    for tid in tids:
        try:
            with open(f"/proc/{int(pid)}/task/{int(tid)}/schedstat", "rb") as f:
                ran, waited = f.read().split()[:2]
            total += int(ran) + int(waited)
            found = True
        except (OSError, ValueError):
            continue
    return total / 1e9 if found else None


class ActivityWatch:
    """Per worker: did its working threads run or wait for a CPU since the last look?"""

    #: s of activity between two looks that count as work getting on: a thread that only wakes
    #: to find nothing to do (a timer, a signal) uses microseconds
    LEAST = 0.001

    def __init__(self) -> None:
        self._last: dict[str, float] = {}

    def active(self, name: str, pid: Optional[int], tids: Optional[Iterable[int]]) -> bool:
        if not pid or not tids:
            return False
        now = thread_activity(pid, tids)
        if now is None:
            return False
        before, self._last[name] = self._last.get(name), now
        return before is not None and now - before >= self.LEAST
