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

import os
import re
import threading
from typing import Iterable, Optional

#: threads of a writer process that do its writing: the loop, zarr's event loop, and the pool
#: its codecs and file writes run in (asyncio's default executor, "asyncio_N"; zarr's own,
#: "zarr_poolN", where `threading.max_workers` is set); and the native threads below
WORK_THREAD_NAMES = ("MainThread", "zarr_io")
WORK_THREAD_PREFIXES = ("asyncio_", "zarr_pool")
#: the bus's own threads: zenoh names its runtimes' threads "app-0", "acc-0", "tx-0", "rx-0",
#: "net-0"; they keep running (keep-alives, other streams) whatever the work does
BUS_THREAD = re.compile(r"^(app|acc|tx|rx|net)-\d+$")


def work_threads(names: Iterable[str] = WORK_THREAD_NAMES, prefixes: Iterable[str] = WORK_THREAD_PREFIXES) -> list[int]:
    """Native ids of this process's threads named `names` or starting with `prefixes`, and of
    the threads native code started (but the bus's)."""
    names, prefixes = set(names), tuple(prefixes)
    python = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    chosen = {tid for tid, name in python.items() if name in names or name.startswith(prefixes)}
    return sorted(chosen | set(native_work_threads(set(python))))


def native_work_threads(python_ids: set[int]) -> list[int]:
    """Threads of this process that Python did not start, but the bus's: the pools native
    libraries start, such as those zarrs encodes a stream's chunks on (rayon's, which keep the
    name of the thread that started them) and stores them from (tokio's "tokio-rt-worker", in
    zarrs and in object_store; write_pipeline.py). Idle ones add nothing to the activity."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except (OSError, ValueError):
        return []  # no /proc: the named threads only
    out = []
    for tid in tids:
        if tid in python_ids:
            continue
        try:
            with open(f"/proc/self/task/{tid}/comm", "rb") as f:
                name = f.read().strip().decode(errors="replace")
        except OSError:
            continue  # ended meanwhile
        if not BUS_THREAD.match(name):
            out.append(tid)
    return out


def thread_times(pid: int, tids: Iterable[int]) -> dict[int, float]:
    """Per thread of `tids` of process `pid`: seconds it has run or waited to run (the threads
    that cannot be read, gone or on another machine, are left out)."""
    out = {}
    for tid in tids:
        try:
            with open(f"/proc/{int(pid)}/task/{int(tid)}/schedstat", "rb") as f:
                ran, waited = f.read().split()[:2]
            out[int(tid)] = (int(ran) + int(waited)) / 1e9
        except (OSError, ValueError):
            continue
    return out


def proc_stat_fields(pid: int) -> list[str]:
    """/proc/<pid>/stat's fields from the state (field 3) on, so field n is at n - 3; OSError
    where the process is gone (or there is no /proc)."""
    with open(f"/proc/{int(pid)}/stat", "rb") as f:
        return f.read().rsplit(b")", 1)[1].decode().split()  # (the name in parentheses may hold spaces)


def process_start(pid: int) -> Optional[int]:
    """When process `pid` started (clock ticks since boot, /proc/<pid>/stat's starttime): a pid
    the kernel gave to another process since has another. None where it cannot be read."""
    try:
        return int(proc_stat_fields(pid)[19])  # field 22
    except (OSError, ValueError, IndexError):
        return None


def thread_activity(pid: int, tids: Iterable[int]) -> Optional[float]:
    """Seconds the threads `tids` of process `pid` have run or waited to run, summed; None where
    none of them can be read (another machine's process, a process gone, no schedstat)."""
    times = thread_times(pid, tids)
    return sum(times.values()) if times else None


class ActivityWatch:
    """Per worker: have its working threads run or waited for a CPU for LEAST since the
    activity last counted? (Counted from there, not from the last look: a writer mostly blocked
    on a slow disk gathers its milliseconds over many looks.) Counted per thread: a pool thread
    that ends takes its time with it, which must not hide the others' (a thread new since the
    count counts whole)."""

    #: s of activity that count as work getting on
    LEAST = 0.001

    def __init__(self) -> None:
        self._counted: dict[tuple[str, int], dict[int, float]] = {}
        self._started: dict[tuple[str, int], Optional[int]] = {}  # process_start when first seen

    def active(self, name: str, pid: Optional[int], tids: Optional[Iterable[int]]) -> bool:
        if not pid or not tids:
            return False
        now = thread_times(pid, tids)
        if not now:
            return False
        key = (name, int(pid))  # a restarted worker starts afresh
        start = process_start(pid)
        if key not in self._counted:
            self._counted[key], self._started[key] = now, start
            return False
        if start != self._started[key]:
            return False  # the worker is gone and its pid another process's (whose main thread has the same id)
        before = self._counted[key]
        if sum(t - before.get(tid, 0.0) for tid, t in now.items()) >= self.LEAST:
            self._counted[key] = now
            return True
        return False
