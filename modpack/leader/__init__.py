"""Leader arms: GELLO-style kinematic replicas of a follower arm, generated from its URDF.

`generate(spec)` reads the follower's chain, chooses a Dynamixel servo per joint (the lightest
that holds the printed arm up with a safety margin) and returns leader.urdf, motors.yaml and
report.md; `modpack leader generate` is the command that writes them.

The generator's names load on first use: a process that only drives servos (the arms module,
the bus emulator: `modpack.leader.dxl`, `.driver`) does not pay for the URDF and mesh stack
(yourdfpy, trimesh, scipy.stats), which costs seconds of start-up on a loaded machine.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "LeaderArm": "modpack.leader.generator", "generate": "modpack.leader.generator",
    "write_leader_arm": "modpack.leader.generator", "LeaderGenerationError": "modpack.leader.errors",
    "LeaderSpec": "modpack.leader.spec", "spec_from_config": "modpack.leader.spec", "spec_from_urdf": "modpack.leader.spec",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
