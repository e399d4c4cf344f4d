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

Neither is required: without them the loop runs, and `Realtime.describe()` says what was not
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
    """Both requests for the loop run by the calling thread, from the `realtime` config (a
    context manager), held until `close()`, which the same thread calls."""

    def __init__(self, wake_latency_us: Optional[int] = 0, slice_us: Optional[int] = 100):
        self.wake = WakeLatency(wake_latency_us)
        self.slice_us = None if slice_us is None else int(slice_us)
        self.slice_refused: Optional[str] = None

    @classmethod
    def from_config(cls, node) -> "Realtime":
        """From the `realtime` config node (None: ask nothing)."""
        if node is None:
            return cls(None, None)
        return cls(node.get("cpu_wake_latency_us"), node.get("cpu_slice_us"))

    def open(self) -> "Realtime":
        self.wake.open()
        if self.slice_us is not None:
            try:
                self.slice_refused = request_slice(self.slice_us)
            except BaseException:
                self.wake.close()  # nothing stays held when open() fails
                raise
        return self

    def close(self) -> None:
        self.wake.close()
        if self.slice_us is not None and self.slice_refused is None:
            reset_slice()

    @property
    def refused(self) -> bool:
        return bool(self.wake.refused or self.slice_refused)

    def describe(self) -> str:
        """A few words for the dashboard and the benches."""
        if self.slice_us is None:
            slice_part = "no slice request"
        elif self.slice_refused:
            slice_part = f"{self.slice_us} us slice not granted ({self.slice_refused})"
        else:
            slice_part = f"{self.slice_us} us scheduler slice"
        return f"{self.wake.describe()}; {slice_part}"

    def __enter__(self) -> "Realtime":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
