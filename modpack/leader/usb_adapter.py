"""The USB serial adapter's latency timer (FTDI chips: the U2D2 and most RS-485/TTL adapters).

An FTDI chip holds the bytes it receives until its 62-byte buffer fills or its latency timer
runs out, 16 ms by default. Every status packet shorter than that (a ping's answer, the tail
of a sync read) then reaches the PC up to 16 ms late, past the driver's packet timeout, which
assumes `modules.arms.latency_timer` (ms). The servos would look dead ("does not answer"),
so the driver checks the timer before its first packet. Above that latency it first asks the
kernel for the port's low-latency mode (the serial ioctl any user who may open the port may
make; ftdi_sio then sets the chip's timer to 1 ms), then writes 1 to the sysfs file (root, or
the udev rule in the README), and otherwise stops with the command that fixes it. Adapters
without the file (CDC-ACM boards such as the OpenRB-150, the emulator's pseudo-terminals)
have no such delay and are left alone.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Optional

#: where the kernel's usb-serial drivers (ftdi_sio) publish each port's latency timer (ms)
SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")
LOWEST_MS = 1  # ms, the shortest timer an FTDI chip takes


class AdapterLatencyError(RuntimeError):
    """The adapter's latency timer is too long for the loop and cannot be lowered (one line)."""


def latency_file(port: str, sysfs: Optional[Path] = None) -> Optional[Path]:
    """The latency_timer file of the adapter behind `port` (a /dev/serial/by-id/... link is
    followed to its ttyUSBn), or None when the port has none."""
    name = Path(os.path.realpath(port)).name
    path = (SYSFS_USB_SERIAL if sysfs is None else sysfs) / name / "latency_timer"
    return path if path.is_file() else None


def _lower(path: Path) -> None:
    path.write_text(f"{LOWEST_MS}\n")


def _read(path: Path) -> Optional[int]:
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def ensure_latency(port: str, assumed_ms: float, low_latency: Optional[Callable[[], None]] = None,
                   sysfs: Optional[Path] = None) -> Optional[str]:
    """Make the adapter's latency timer at most `assumed_ms`, the port already open.
    `low_latency` asks the kernel for the open port's low-latency mode (pyserial's
    `set_low_latency_mode(True)`). Returns a short note of what changed, None when nothing
    had to; raises AdapterLatencyError when the timer stays too long."""
    path = latency_file(port, sysfs)
    if path is None:
        return None
    current = _read(path)
    limit = max(assumed_ms, LOWEST_MS)  # a chip at 1 ms is as fast as it goes, whatever the config assumes
    if current is None or current <= limit:
        return None  # unreadable: not guessed at (the packet timeout will tell)
    name = path.parent.name
    if low_latency is not None:
        try:
            low_latency()
        except (OSError, ValueError, NotImplementedError):
            pass  # not this driver's ioctl: the sysfs file is the other way
        now = _read(path)
        if now is not None and now <= limit:
            return f"{name} USB latency {current} -> {now} ms (low-latency mode)"
    try:
        _lower(path)
    except OSError as err:
        raise AdapterLatencyError(
            f"{port}: the adapter's USB latency timer is {current} ms, above the {assumed_ms:g} ms that "
            f"modules.arms.latency_timer assumes, and it cannot be lowered ({err.strerror or err}); run "
            f"'echo {LOWEST_MS} | sudo tee {path}', or add the udev rule from the README (Arms)") from None
    now = _read(path)
    if now is None or now > limit:
        raise AdapterLatencyError(f"{port}: the adapter kept its USB latency timer at {now} ms after it was "
                                  f"set to {LOWEST_MS}; set modules.arms.latency_timer={now}")
    return f"{name} USB latency {current} -> {now} ms"
