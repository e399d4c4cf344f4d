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

#: threads of a writer process that do its writing: the loop, zarr's event loop, and the pool
#: its codecs and file writes run in (asyncio's default executor, "asyncio_N"; zarr's own,
#: "zarr_poolN", where `threading.max_workers` is set)
WORK_THREAD_NAMES = ("MainThread", "zarr_io")
WORK_THREAD_PREFIXES = ("asyncio_", "zarr_pool")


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
    """Per worker: have its working threads run or waited for a CPU for LEAST since the
    activity last counted? (Counted from there, not from the last look: a writer mostly blocked
    on a slow disk gathers its milliseconds over many looks.)"""

    #: s of activity that count as work getting on
    LEAST = 0.001

    def __init__(self) -> None:
        self._counted: dict[tuple[str, int], float] = {}

    def active(self, name: str, pid: Optional[int], tids: Optional[Iterable[int]]) -> bool:
        if not pid or not tids:
            return False
        now = thread_activity(pid, tids)
        if now is None:
            return False
        key = (name, int(pid))  # a restarted worker starts afresh
        before = self._counted.setdefault(key, now)
        if now - before >= self.LEAST:
            self._counted[key] = now
            return True
        return False
