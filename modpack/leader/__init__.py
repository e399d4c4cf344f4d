"""Leader arms: GELLO-style kinematic replicas of a follower arm, generated from its URDF.

`generate(spec)` reads the follower's chain, chooses a Dynamixel servo per joint (the lightest
that holds the printed arm up with a safety margin) and returns leader.urdf, motors.yaml and
report.md; `modpack leader generate` is the command that writes them.
"""

from modpack.leader.errors import LeaderGenerationError

# The generator's modules (URDF parsing, workspace sampling: seconds of imports) load on first
# use, so that `modpack.leader.errors` or the emulator can be imported without them.
_LAZY = {
    "LeaderArm": "modpack.leader.generate", "generate": "modpack.leader.generate",
    "write_leader_arm": "modpack.leader.generate", "LeaderSpec": "modpack.leader.spec",
    "spec_from_config": "modpack.leader.spec", "spec_from_urdf": "modpack.leader.spec",
}

__all__ = ["LeaderGenerationError", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'modpack.leader' has no attribute {name!r}")
