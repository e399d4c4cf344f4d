"""The head module's own bus messages (streams `head/target` and `head/status`)."""

from __future__ import annotations

import numpy as np

from modpack.bus.codec import Message, message
from modpack.bus.reports import JSON_OBJECT

TARGET_STREAM = "head/target"
STATUS_STREAM = "head/status"


@message
class HeadTarget(Message):
    """What the head module commanded this tick; the recorder stores `action` as the head action.

    action: the robot's head action segment, `representation` xyz_rot6d (x, y, z m and the
    6D rotation of the camera pose the command reaches, base frame) or pitch_yaw (rad).
    segment: name of the action segment it fills (robot.action[].name).
    position: rad, the neck joint command (the same as cmd/<neck group>).
    target: requested camera pose T_neck in the base frame, x, y, z (m) + 6D rotation.
    position_error (m), rotation_error (rad): target to reached pose.
    clamped: the target was out of reach and the nearest reachable pose was commanded.
    holding: no fresh headset pose: the neck holds.
    pose_age: s, age of the headset pose used (-1 when there is none).
    """

    action: np.ndarray
    representation: str
    segment: str
    position: np.ndarray
    target: np.ndarray
    position_error: float
    rotation_error: float
    clamped: bool
    holding: bool
    pose_age: float


@message
class HeadStatus(Message):
    """The head module's figures, JSON, twice a second: headset pose stream, solver, video."""

    JSON = {"report": JSON_OBJECT}
    report: str
