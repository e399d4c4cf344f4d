"""What a device emulator's child process needs to follow the expert operator on the bus.

The scripted phone, the scripted headset and the leader-arm emulator run in child processes
of the modules that start them. With the expert operator (operator=scripted with a task that
has an expert plan) each opens its own bus connection and keeps the latest target the
expert sent on its stream (keys.operator_*): the expert moves the devices, the modules read
them as they read a person's.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

from modpack.bus.session import Bus, BusSettings


def child_settings(bus: Bus) -> dict:
    """Plain (JSON) settings for a child process of `bus`'s process: it listens on a local
    port of its own and connects where its parent does."""
    s = bus.settings
    return dataclasses.asdict(dataclasses.replace(s, listen=[s.local_endpoint]))


class Follow:
    """One bus connection in a device emulator's process, with the latest message of each of
    its streams (`latest(stream)`: None before the first)."""

    def __init__(self, settings: dict, process: str, streams: dict[str, type]):
        self.bus = Bus(BusSettings(**settings), process)
        self.subs = {stream: self.bus.subscribe(stream, msg_type) for stream, msg_type in streams.items()}

    def latest(self, stream: str) -> Optional[object]:
        return self.subs[stream].latest

    def close(self) -> None:
        self.bus.close()
