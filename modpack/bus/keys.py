"""Key expressions: every stream lives under <namespace>/<robot>/<stream>."""

from __future__ import annotations


def command_stream(group: str) -> str:
    return f"cmd/{group}"


def state_stream(group: str) -> str:
    return f"state/{group}"


def wrench_stream(group: str) -> str:
    return f"state/{group}/wrench"


def camera_stream(camera: str) -> str:
    return f"camera/{camera}"


def depth_stream(camera: str) -> str:
    return f"camera/{camera}/depth"


BASE_COMMAND = "cmd/base"
BASE_STATE = "state/base"
BRIDGE_STATUS = "bridge/status"
STATS_PREFIX = "@stats"
ALIVE_PREFIX = "@alive"

# What the expert operator (operator=scripted with a task) wants its devices at; the device
# emulators (leader arms, scripted phone, scripted headset) follow them, never the robot.
def operator_hand_stream(arm: str) -> str:
    return f"operator/hand/{arm}"


OPERATOR_WALK = "operator/walk"
OPERATOR_HEAD = "operator/head"

SIM_STATE = "sim/state"
SIM_RESET = "sim/reset"
