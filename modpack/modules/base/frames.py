"""The frames and equations of the base mapping (paper, section 3.2.2, "Mobile Base").

Frames (every quantity below says which one it is in):

- ``xr``       WebXR session reference space ('local'): +x right, +y up, +z back; origin and
               heading where the phone's AR session started. Poses from the page are here.
- ``viewer``   the phone's camera (WebXR viewer space): +x screen-right, +y screen-up,
               +z out of the screen (the rear camera looks along -z).
- ``session``  `xr` in the robot convention (change of basis A): +x forward, +y left, +z up.
- ``device``   `viewer` in the robot convention: +x out of the rear camera, +y screen-left,
               +z screen-up; origin at the camera.
- ``mount``    the camera mount centre on the backpack, with the operator's body axes
               (+x forward, +y left, +z up). R_m is its orientation in `device`.
- ``operator`` the operator's centre of rotation; same axes as `mount`.
- ``odom``     the robot base's odometry frame (state/base pose, cmd/base target).

Equations, in that order:

    p_r = A p_xr,  R_r = A R_xr A^T                          (xr -> session / device)
    p_c = p_r + R_r p_d,  R_c = R_r R_m                      (device -> mount)
    p_o = p_c + R_c p_u,  R_o = R_c                          (mount -> operator)
    R_rel = R_w R_s^-1,  p_t = p_w + R_rel (p_o - p_s),  R_t = R_rel R_o   (session -> odom)

(p_s, R_s) is the operator's pose in `session` when the reference was taken (R_s is its
heading: a rotation about the vertical only, so a slightly tilted mount cannot tilt the walk),
(p_w, R_w) the robot base's pose in `odom` at that moment. The base target is x, y and the
yaw of (p_t, R_t). Rotations are scipy `Rotation`s throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from modpack.angles import wrap

#: Change of basis A from the WebXR convention (+x right, +y up, +z back) to the robot
#: convention (+x forward, +y left, +z up): robot x = -xr z, robot y = -xr x, robot z = xr y.
A = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
A_ROTATION = Rotation.from_matrix(A)
A_ROTATION_INV = A_ROTATION.inv()


@dataclass(frozen=True)
class Pose:
    """A position (m) and orientation; the frame is named where a Pose is used."""

    p: np.ndarray
    R: Rotation


@dataclass(frozen=True)
class PhoneGeometry:
    """Where the phone sits on the operator: the offsets of the paper's equation (1)."""

    device_offset: np.ndarray  # p_d, m, in `device`: camera -> camera mount centre
    mount_rotation: Rotation  # R_m, orientation of `mount` in `device`
    operator_offset: np.ndarray  # p_u, m, in `mount`: mount centre -> operator's centre of rotation

    @classmethod
    def make(cls, device_offset, mount_rotation_deg, operator_offset) -> "PhoneGeometry":
        return cls(np.asarray(device_offset, float).reshape(3),
                   Rotation.from_euler("XYZ", np.asarray(mount_rotation_deg, float), degrees=True),
                   np.asarray(operator_offset, float).reshape(3))

    def with_operator_offset(self, operator_offset) -> "PhoneGeometry":
        return PhoneGeometry(self.device_offset, self.mount_rotation, np.asarray(operator_offset, float).reshape(3))


def heading(R: Rotation) -> float:
    """Yaw (rad) of a rotation: the angle of its x axis about the vertical (ZYX Euler)."""
    return float(R.as_euler("ZYX")[0])


def yaw_rotation(yaw: float) -> Rotation:
    return Rotation.from_euler("z", float(yaw))


# --------------------------------------------------------------------------- forward chain
def xr_to_session(p_xr, q_xr) -> Pose:
    """Change of basis: the viewer pose in `xr` (position, quaternion x, y, z, w) to
    (p_r, R_r): the `device` frame's pose in `session`."""
    R_xr = Rotation.from_quat(np.asarray(q_xr, float))
    return Pose(A @ np.asarray(p_xr, float), A_ROTATION * R_xr * A_ROTATION_INV)


def device_to_mount(device: Pose, geometry: PhoneGeometry) -> Pose:
    """(p_c, R_c): the `mount` frame's pose in `session`, from the device pose (p_r, R_r)."""
    return Pose(device.p + device.R.apply(geometry.device_offset), device.R * geometry.mount_rotation)


def mount_to_operator(mount: Pose, geometry: PhoneGeometry) -> Pose:
    """(p_o, R_o): the operator's centre of rotation in `session`, from the mount pose (p_c, R_c)."""
    return Pose(mount.p + mount.R.apply(geometry.operator_offset), mount.R)


def operator_pose(p_xr, q_xr, geometry: PhoneGeometry) -> Pose:
    """The whole chain: a WebXR viewer pose to the operator's pose (p_o, R_o) in `session`."""
    return mount_to_operator(device_to_mount(xr_to_session(p_xr, q_xr), geometry), geometry)


@dataclass(frozen=True)
class Reference:
    """The pairing of a session pose with a robot pose, taken when driving (re)starts."""

    p_s: np.ndarray  # m, operator position in `session` at the reference
    R_s: Rotation  # operator heading in `session` at the reference (about the vertical only)
    p_w: np.ndarray  # m, base position in `odom` at the reference (z = 0)
    R_w: Rotation  # base heading in `odom` at the reference
    R_rel: Rotation = field(init=False, repr=False)  # R_w R_s^-1, fixed for the reference's life

    def __post_init__(self) -> None:
        object.__setattr__(self, "R_rel", self.R_w * self.R_s.inv())

    @classmethod
    def take(cls, operator: Pose, base_pose) -> "Reference":
        """Reference the operator pose (in `session`) to the base pose (x, y, yaw in `odom`)."""
        x, y, yaw = (float(v) for v in base_pose)
        return cls(operator.p.copy(), yaw_rotation(heading(operator.R)), np.array([x, y, 0.0]), yaw_rotation(yaw))

    def target(self, operator: Pose) -> np.ndarray:
        """The base target (x m, y m, yaw rad in `odom`) for an operator pose in `session`."""
        p_t = self.p_w + self.R_rel.apply(operator.p - self.p_s)
        R_t = self.R_rel * operator.R
        return np.array([p_t[0], p_t[1], heading(R_t)])


# --------------------------------------------------------------------------- inverse chain
def phone_pose(operator: Pose, geometry: PhoneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The WebXR viewer pose (p_xr, quaternion x, y, z, w in `xr`) of a phone worn by an
    operator at `operator` (in `session`): the chain above run backwards. Used by the
    scripted phone and the tests."""
    R_c = operator.R
    p_c = operator.p - R_c.apply(geometry.operator_offset)
    R_r = R_c * geometry.mount_rotation.inv()
    p_r = p_c - R_r.apply(geometry.device_offset)
    R_xr = A_ROTATION_INV * R_r * A_ROTATION
    return A.T @ p_r, R_xr.as_quat()


def upright(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    """An operator standing upright at (x, y, z) in `session`, facing `yaw`."""
    return Pose(np.array([x, y, z], float), yaw_rotation(yaw))
