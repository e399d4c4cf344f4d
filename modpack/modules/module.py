"""Base class of a teleoperation module."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from modpack.runtime.process import LoopProcess


class Module(LoopProcess):
    """A module turns operator devices into robot commands, in its own process.

    Register it under `modpack.modules` (entry point) with the name used in `modules=[...]`;
    its config is `conf/modules/<name>.yaml`, reachable as `cfg.modules.<name>`.
    """

    kind: ClassVar[str] = "module"
    #: False for a module that only changes another one's behaviour (haptics changes arms).
    runs_process: ClassVar[bool] = True

    @classmethod
    def drives(cls, cfg) -> list[str]:
        """The command streams this module owns: joint group names and/or "base"."""
        return []

    @classmethod
    def outputs(cls, cfg) -> dict[str, type]:
        """Data streams this module publishes beyond the command streams it drives, by stream
        name -> message type (e.g. arms: leader/<arm>). Status and stats streams are not listed."""
        return {}

    @classmethod
    def missing_devices(cls, cfg) -> list[str]:
        """What the config lacks to reach this module's real devices (with operator=hardware:
        a serial port, the headset's address), one line each naming the field to set. The
        stage says the first before anything starts; nothing has a default address."""
        return []

    @classmethod
    def calibration_files(cls, cfg) -> list[Path]:
        """Files this module reads its calibration from (whether or not they exist yet)."""
        return []
