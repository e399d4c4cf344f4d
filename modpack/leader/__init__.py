"""Leader arms: GELLO-style kinematic replicas of a follower arm, generated from its URDF.

`generate(spec)` reads the follower's chain, chooses a Dynamixel servo per joint (the lightest
that holds the printed arm up with a safety margin) and returns leader.urdf, motors.yaml and
report.md; `modpack leader generate` is the command that writes them.
"""

from modpack.leader.errors import LeaderGenerationError
from modpack.leader.generate import LeaderArm, generate, write_leader_arm
from modpack.leader.spec import LeaderSpec, spec_from_config, spec_from_urdf

__all__ = [
    "LeaderArm", "LeaderGenerationError", "LeaderSpec", "generate", "spec_from_config", "spec_from_urdf",
    "write_leader_arm",
]
