"""What a control loop asks of the operating system so that it wakes on time.

Two requests, both from the `realtime` config, both measured by `modpack bench leader`:

- CPU wake-up latency (PM QoS). A loop that sleeps between ticks is woken by a timer. When the
  CPU it wakes on sits in an idle state, leaving that state costs its exit latency:
  microseconds on bare metal, up to a millisecond and more for a halted vCPU in a virtual
  machine, whose host must reschedule it. While a process holds `/dev/cpu_dma_latency` open
  with N (us) written to it, no CPU enters an idle state slower than N to leave. It is the
  request latency-sensitive tools make (cyclictest holds 0 by default, as does tuned's
  latency-performance profile), and it ends when the file is closed, so it lasts exactly as
  long as the loop that asked. The cost is power: with 0, idle CPUs poll. The file is root's;
  a udev rule gives a user access (README, "Real time").
- Scheduler time slice (EEVDF, Linux 6.12 and later). A task that asks for a short slice with
  sched_setattr may preempt the running task as soon as it wakes, instead of waiting for that
  task's slice to run out (0.75-3 ms by default). Asking needs no privilege. It applies to the
  calling thread, the one that runs the loop, and is given back (the kernel's slice again) on
  close.

A third, for the loop's thread once its setup is done:

- Real-time scheduling class (SCHED_FIFO at a priority). A normal-class thread, even with a
  short slice, shares a busy CPU with whatever else is runnable: beside a recorder's writers and
  their bus threads on two cores, the arms loop's period-error p99 went from 0.04 to 2.8 ms
  (`modpack bench record`). A SCHED_FIFO thread runs as soon as it wakes, ahead of every normal
  thread. It needs root, CAP_SYS_NICE or an rtprio limit (limits.conf); it is taken with
  SCHED_RESET_ON_FORK so that nothing the loop starts inherits it. A loop that cannot keep up
  would, at SCHED_FIFO, take its CPU from everything else, so after FIFO_GIVE_UP_OVERRUNS
  overruns in a row it gives the class back and says so (the kernel's own throttle, 95 % of each
  second, is the last guard).

None is required: without them the loop runs, and `Realtime.describe()` says what was not
granted and why, for the dashboard and the benches.
"""

from __future__ import annotations

import ctypes
import os
import platform
import struct
from typing import Optional

PM_QOS_DEVICE = "/dev/cpu_dma_latency"
SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}  # syscall numbers (Python's os module has no sched_setattr)
SCHED_GETATTR = {"x86_64": 315, "aarch64": 275}
SCHED_FLAG_RESET_ON_FORK = 0x01
FIFO_GIVE_UP_OVERRUNS = 50  # ticks in a row that overran their period: the loop gives SCHED_FIFO back
_SCHED_ATTR = struct.Struct("=IIQiIQQQ")  # sched_attr, first version (48 bytes): size, policy, flags, nice, priority, runtime, deadline, period


class WakeLatency:
    """Holds a PM QoS CPU wake-up latency request for as long as it is open (a context manager;
    `close()` is safe to call twice). `latency_us=None` asks for nothing."""

    def __init__(self, latency_us: Optional[int], device: str = PM_QOS_DEVICE):
        self.latency_us = None if latency_us is None else int(latency_us)
        self.device = device
        self.refused: Optional[str] = None  # why the request is not held (None: held, or none asked)
        self._fd: Optional[int] = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def open(self) -> "WakeLatency":
        if self.latency_us is None or self._fd is not None:
            return self
        if self.latency_us < 0:
            raise ValueError(f"wake-up latency must be >= 0 us, got {self.latency_us}")
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except OSError as err:
            self.refused = f"{self.device}: {err.strerror or err}"
            return self
        try:
            os.write(fd, struct.pack("=i", self.latency_us))  # the kernel takes a native s32
        except OSError as err:
            os.close(fd)
            self.refused = f"{self.device}: {err.strerror or err}"
            return self
        self._fd = fd
        self.refused = None
        return self

    def close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # closing the file withdraws the request

    def describe(self) -> str:
        if self.latency_us is None:
            return "no wake-up latency request"
        if self.held:
            return f"CPU wake-up latency held at {self.latency_us} us"
        return f"CPU wake-up latency not held ({self.refused})"

    def __enter__(self) -> "WakeLatency":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def _sched_attr_syscall(table: dict) -> Optional[int]:
    return table.get(platform.machine())


def thread_slice_us(tid: int = 0) -> Optional[float]:
    """The thread's scheduler slice (us: the one it asked for, else the kernel's own; 0 on a
    kernel older than EEVDF slices; None when this machine cannot tell)."""
    number = _sched_attr_syscall(SCHED_GETATTR)
    if number is None:
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    buf = ctypes.create_string_buffer(_SCHED_ATTR.size)
    if libc.syscall(number, tid, buf, _SCHED_ATTR.size, 0) != 0:
        return None
    return _SCHED_ATTR.unpack(buf.raw)[5] / 1000.0


def request_slice(slice_us: int, tid: int = 0) -> Optional[str]:
    """Ask for a `slice_us` scheduler slice for the thread (0: the calling one), keeping its
    policy (normal) and nice value. None when granted, else why not (one line)."""
    if slice_us <= 0:
        raise ValueError(f"slice must be > 0 us, got {slice_us}")
    refused = _set_slice_ns(int(slice_us * 1000), tid)
    if refused is None and thread_slice_us(tid) != slice_us:
        return "this kernel does not take a slice request (EEVDF custom slices need Linux 6.12 or later)"
    return refused


def reset_slice(tid: int = 0) -> None:
    """Back to the kernel's own slice (a request of 0)."""
    _set_slice_ns(0, tid)


def _set_slice_ns(runtime_ns: int, tid: int) -> Optional[str]:
    number = _sched_attr_syscall(SCHED_SETATTR)
    if number is None:
        return f"sched_setattr is not known on {platform.machine()}"
    try:
        nice = os.getpriority(os.PRIO_PROCESS, tid)
        policy = os.sched_getscheduler(tid)
    except OSError as err:
        return f"sched_setattr: {err.strerror}"
    flags = SCHED_FLAG_RESET_ON_FORK if policy & os.SCHED_RESET_ON_FORK else 0  # kept as it was
    policy &= ~os.SCHED_RESET_ON_FORK
    if policy not in (os.SCHED_OTHER, os.SCHED_BATCH, os.SCHED_IDLE):
        return f"the thread runs under scheduling policy {policy} (real time), which has no slice to ask for"
    attr = ctypes.create_string_buffer(_SCHED_ATTR.pack(_SCHED_ATTR.size, policy, flags, nice, 0, runtime_ns, 0, 0))
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(number, tid, attr, 0) != 0:
        return f"sched_setattr: {os.strerror(ctypes.get_errno())}"
    return None


class Realtime:
    """The requests for the loop run by the calling thread, from the `realtime` config (a
    context manager): the wake-up latency and the slice from `open()`, SCHED_FIFO from
    `enter_fifo()` (after the loop's setup: a model compile at SCHED_FIFO would hold a CPU for
    seconds), all held until `close()`, which the same thread calls."""

    def __init__(self, wake_latency_us: Optional[int] = 0, slice_us: Optional[int] = 100,
                 fifo_priority: Optional[int] = None):
        self.wake = WakeLatency(wake_latency_us)
        self.slice_us = None if slice_us is None else int(slice_us)
        self.slice_refused: Optional[str] = None
        self.fifo_priority = None if fifo_priority is None else int(fifo_priority)
        if self.fifo_priority is not None and not 1 <= self.fifo_priority <= 98:
            raise ValueError(f"SCHED_FIFO priority must be in [1, 98], got {self.fifo_priority}")
        self.fifo_refused: Optional[str] = None  # why the thread is not at SCHED_FIFO (None: it is, or none asked)
        self.fifo_held = False
        self._overruns_in_a_row = 0

    @classmethod
    def from_config(cls, node) -> "Realtime":
        """From the `realtime` config node (None: ask nothing)."""
        if node is None:
            return cls(None, None)
        return cls(node.get("cpu_wake_latency_us"), node.get("cpu_slice_us"), node.get("cpu_fifo_priority"))

    def open(self) -> "Realtime":
        self.wake.open()
        if self.slice_us is not None:
            try:
                self.slice_refused = request_slice(self.slice_us)
            except BaseException:
                self.wake.close()  # nothing stays held when open() fails
                raise
        return self

    def enter_fifo(self) -> "Realtime":
        """SCHED_FIFO at `fifo_priority` for the calling thread (None asked: nothing)."""
        if self.fifo_priority is None or self.fifo_held:
            return self
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(self.fifo_priority))
        except PermissionError:
            self.fifo_refused = "SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio limit"
        except (OSError, AttributeError) as err:
            self.fifo_refused = f"SCHED_FIFO: {getattr(err, 'strerror', None) or err}"
        else:
            self.fifo_held, self.fifo_refused, self._overruns_in_a_row = True, None, 0
        return self

    def tick(self, overran: bool) -> None:
        """After each tick of the loop: a loop at SCHED_FIFO that overran FIFO_GIVE_UP_OVERRUNS
        ticks in a row gives the class back (it would hold its CPU from every other process)."""
        if not self.fifo_held:
            return
        self._overruns_in_a_row = self._overruns_in_a_row + 1 if overran else 0
        if self._overruns_in_a_row >= FIFO_GIVE_UP_OVERRUNS:
            self.leave_fifo(f"SCHED_FIFO given back after {FIFO_GIVE_UP_OVERRUNS} overruns in a row")

    def leave_fifo(self, why: Optional[str] = None) -> None:
        """The normal class again (with the slice asked for, where it was granted)."""
        if not self.fifo_held:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER | os.SCHED_RESET_ON_FORK, os.sched_param(0))
        except OSError:
            pass
        self.fifo_held = False
        self.fifo_refused = why
        if self.slice_us is not None and self.slice_refused is None:
            self.slice_refused = request_slice(self.slice_us)  # the class change took the slice with it

    def close(self) -> None:
        self.leave_fifo()
        self.wake.close()
        if self.slice_us is not None and self.slice_refused is None:
            reset_slice()

    @property
    def refused(self) -> bool:
        return bool(self.wake.refused or self.slice_refused or self.fifo_refused)

    def describe(self) -> str:
        """A few words for the dashboard and the benches."""
        if self.slice_us is None:
            slice_part = "no slice request"
        elif self.slice_refused:
            slice_part = f"{self.slice_us} us slice not granted ({self.slice_refused})"
        else:
            slice_part = f"{self.slice_us} us scheduler slice"
        parts = [self.wake.describe(), slice_part]
        if self.fifo_held:
            parts.append(f"SCHED_FIFO at priority {self.fifo_priority}")
        elif self.fifo_refused:
            parts.append(f"SCHED_FIFO not held ({self.fifo_refused})")
        return "; ".join(parts)

    def __enter__(self) -> "Realtime":
        return self.open().enter_fifo()

    def __exit__(self, *exc) -> None:
        self.close()
