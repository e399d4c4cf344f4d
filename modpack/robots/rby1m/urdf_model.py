"""URDF of the Rainbow Robotics RB-Y1m, built from public figures.

No installable package ships this robot's description, so this module builds one with
yourdfpy's data classes: a fixed-base tree rooted at the holonomic base (which is
planar-controlled elsewhere, so it has no wheel joints), the 6-DoF torso, two 7-DoF arms
that end at the wrist F/T sensor with a one-coordinate gripper (finger opening, metres),
and the 2-DoF pan-tilt head that carries the camera mount.

Every figure sits in a typed table below, with a comment naming its source and unit, so
that checking one against its source is a one-line comparison. Nearly all are Rainbow
Robotics' own, from the RB-Y1m model of their SDK (`SDK_MODEL`); the few that are not
public say "estimate" and how they were made. The left arm's joint frames are the right
arm's reflected in the sagittal (x-z) plane, which reproduces the SDK's left-arm joints
and makes the two arms exact kinematic mirror images; each arm keeps its own published
masses and inertias.

Regenerate the committed file with
    python -m modpack.robots.rby1m.urdf_model > modpack/robots/rby1m/rby1m.urdf
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import yourdfpy
from lxml import etree

Vec3 = tuple[float, float, float]

# Where the figures come from. "SDK" in a comment below means this file; the name after
# it is the <link> or <joint> element the figure is read from. The file was last changed in
# the SDK's 610870a8 (2025-10-10, arm inertias) and 4497de16 (2025-09-25, shoulder frames).
SDK_MODEL = (
    "github.com/RainbowRobotics/rby1-sdk models/rby1m/urdf/model.urdf "
    "(robot RBY1_M, commit 38df3267e617d22644f6686e8a7e3c4eac3ce2ee)"
)


@dataclass(frozen=True)
class Body:
    """Mass properties of one link, expressed in that link's frame."""

    mass: float  # kg
    com: Vec3  # m, centre of mass
    # kg m^2, about the COM, in the link's axes: ixx ixy ixz iyy iyz izz
    inertia: tuple[float, float, float, float, float, float]

    def tensor(self) -> np.ndarray:
        ixx, ixy, ixz, iyy, iyz, izz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint: its frame in the parent link, its axis and its limits."""

    xyz: Vec3  # m, joint origin in the parent link
    rpy: Vec3  # rad, fixed-axis roll-pitch-yaw of the joint frame
    axis: Vec3  # unit vector in the joint frame
    lower: float  # rad (m for a prismatic joint)
    upper: float  # rad (m)
    velocity: float  # rad/s (m/s)
    effort: float  # N m (N)


_ZERO: Vec3 = (0.0, 0.0, 0.0)
_X: Vec3 = (1.0, 0.0, 0.0)
_Y: Vec3 = (0.0, 1.0, 0.0)
_Z: Vec3 = (0.0, 0.0, 1.0)

# --- Mobile base -------------------------------------------------------------------------
# SDK link "base": the chassis without its wheels.
BASE_BODY = Body(82.93082168, (-0.05361531, -0.00279946, 0.13500266),
                 (2.38184773, 0.00958286, 0.32695003, 4.04857218, -0.01527373, 5.45210782))

# The four mecanum wheels are lumped into `base`: (wheel centre in base, m; wheel body).
# Centres: SDK joints wheel_fr/fl/rr/rl <origin>; bodies: SDK links wheel_*_link. Their
# inertial rpy of (0 0 pi) leaves these tensors unchanged (their ixz and iyz are zero).
_WHEEL_R = Body(2.54410022, (-0.00010511, 0.00094580, 0.0),  # SDK wheel_fr_link, wheel_rr_link
                (0.00470985, -0.00000025, 0.0, 0.00616429, 0.0, 0.00470754))
_WHEEL_L = Body(2.54417879, (-0.00010433, -0.00094577, 0.0),  # SDK wheel_fl_link, wheel_rl_link
                (0.00471013, 0.00000025, 0.0, 0.00616468, 0.0, 0.00470782))
WHEELS: tuple[tuple[Vec3, Body], ...] = (
    ((0.243, -0.245, 0.076), _WHEEL_R),  # SDK joint wheel_fr
    ((0.243, 0.245, 0.076), _WHEEL_L),  # SDK joint wheel_fl
    ((-0.247, -0.245, 0.076), _WHEEL_R),  # SDK joint wheel_rr
    ((-0.247, 0.245, 0.076), _WHEEL_L),  # SDK joint wheel_rl
)

# --- Torso: joints torso_0..5 move links link_torso_0..5 ----------------------------------
# SDK joints torso_0..5: origin (m), axis, limit lower/upper (rad), velocity (rad/s), effort (N m).
TORSO_JOINTS: tuple[JointSpec, ...] = (
    JointSpec((0.0, 0.0, 0.2965), _ZERO, _X, -0.261799388, 0.261799388, 2.09439510, 270.0),  # torso_0
    JointSpec(_ZERO, _ZERO, _Y, -0.523598776, 1.570796327, 2.09439510, 270.0),  # torso_1
    JointSpec((0.0, 0.0, 0.350), _ZERO, _Y, -2.617993878, 1.570796327, 2.09439510, 270.0),  # torso_2
    JointSpec((0.0, 0.0, 0.350), _ZERO, _Y, -0.785398163, 1.570796327, 3.141592654, 120.0),  # torso_3
    JointSpec(_ZERO, _ZERO, _X, -0.523598776, 0.523598776, 3.141592654, 120.0),  # torso_4
    JointSpec((0.0, 0.0, 0.309426548461), _ZERO, _Z, -2.35619449, 2.35619449, 3.141592654, 120.0),  # torso_5
)
# SDK links link_torso_0..5: mass (kg), COM (m), inertia about the COM (kg m^2).
TORSO_BODIES: tuple[Body, ...] = (
    Body(2.24282123, (-0.08848415, 0.00021367, 0.00000046),  # link_torso_0
         (0.01413496, 0.00092982, -0.00000010, 0.01005357, -0.00000008, 0.01892525)),
    Body(9.72162676, (0.00728955, -0.01728522, 0.06911380),  # link_torso_1
         (0.14862640, -0.00142621, -0.00951385, 0.13854733, -0.00975351, 0.02912982)),
    Body(9.21691850, (0.00653835, -0.01769536, 0.05636582),  # link_torso_2
         (0.12162270, -0.00127910, -0.00831678, 0.11589190, -0.00873271, 0.03094484)),
    Body(4.18679196, (-0.00574156, -0.01725975, 0.00005610),  # link_torso_3
         (0.00849870, 0.00040861, -0.00000263, 0.00929513, -0.00001243, 0.00955442)),
    Body(4.45566276, (-0.09097095, 0.00005085, 0.02601950),  # link_torso_4
         (0.01545991, 0.00001883, -0.00780349, 0.02550888, 0.00000715, 0.01952563)),
    Body(12.59012341, (-0.01338376, 0.00025621, -0.03272487),  # link_torso_5
         (0.21375525, 0.00051520, 0.00880124, 0.16562090, -0.00023995, 0.13308879)),
)

# --- Arms: joints {side}_arm_0..6 move links link_{side}_arm_0..6 --------------------------
# SDK joints right_arm_0..6 (the first hangs off link_torso_5): origin (m, rad), axis,
# limit lower/upper (rad), velocity (rad/s), effort (N m). The shoulder axis (right_arm_0) is
# y tilted 20 deg about x, with link_right_arm_0 keeping link_torso_5's axes. The left arm is
# derived from it by `_mirrored`, which gives the SDK's left_arm_0..6 (whose shoulder height,
# 0.080073452 m, is the same figure rounded).
RIGHT_ARM_JOINTS: tuple[JointSpec, ...] = (
    JointSpec((0.0, -0.220, 0.080073451539), _ZERO, (0.0, 0.93969262, -0.34202014),  # right_arm_0
              -3.141592654, 3.141592654, 3.141592654, 70.0),
    JointSpec(_ZERO, _ZERO, _X, -3.141592654, 0.017453293, 3.141592654, 70.0),  # right_arm_1
    JointSpec(_ZERO, _ZERO, _Z, -3.141592654, 3.141592654, 3.141592654, 70.0),  # right_arm_2
    JointSpec((0.031, 0.0, -0.276), _ZERO, _Y, -2.617993878, 0.017453293, 3.141592654, 40.0),  # right_arm_3
    JointSpec((-0.031, 0.0, -0.256), _ZERO, _Z, -3.141592654, 3.141592654, 6.283185308, 10.0),  # right_arm_4
    JointSpec(_ZERO, _ZERO, _Y, -1.570796327, 1.919862177, 6.283185308, 10.0),  # right_arm_5
    JointSpec(_ZERO, _ZERO, _Z, -2.705260340, 2.705260340, 2.094395102, 8.0),  # right_arm_6
)
# SDK links link_right_arm_0..6: mass (kg), COM (m), inertia about the COM (kg m^2).
RIGHT_ARM_BODIES: tuple[Body, ...] = (
    Body(1.26164242, (-0.00316662, 0.03437181, -0.00000030),  # link_right_arm_0
         (0.00230621, 0.00039024, -0.00000256, 0.00426418, 0.00000118, 0.00432156)),
    Body(2.27287031, (-0.00307855, -0.00124741, -0.01294324),  # link_right_arm_1
         (0.00388490, -0.00001477, 0.00011465, 0.00447034, -0.00010023, 0.00288341)),
    Body(2.46909439, (0.00115434, 0.00196635, -0.16192524),  # link_right_arm_2
         (0.00980269, 0.00005871, 0.00051888, 0.00924560, -0.00045932, 0.00329867)),
    Body(2.26099493, (-0.01603135, -0.00692891, -0.04549811),  # link_right_arm_3
         (0.00822606, 0.00027620, -0.00156570, 0.00844870, 0.00076157, 0.00236614)),
    Body(0.42508710, (-0.00000011, -0.02696036, 0.06182110),  # link_right_arm_4
         (0.00082466, 0.0, 0.0, 0.00075398, -0.00025338, 0.00039794)),
    Body(1.59194395, (0.00318034, -0.00532264, -0.02809655),  # link_right_arm_5
         (0.00256054, -0.00002344, -0.00001563, 0.00257233, 0.00021608, 0.00156092)),
    Body(0.21137279, (0.00066810, -0.00031708, -0.09636043),  # link_right_arm_6
         (0.00013511, -0.00000242, -0.00000102, 0.00014453, 0.00000094, 0.00025431)),
)
# SDK links link_left_arm_0..6, as published. Each has its right-arm counterpart's mass and,
# but for links 4 and 6, its mirrored COM; a few products of inertia are not mirrored (link 0:
# ixz, iyz; link 1: ixy; link 2: ixy, iyz; link 6: ixy, ixz), so they are kept, not derived.
LEFT_ARM_BODIES: tuple[Body, ...] = (
    Body(1.26164242, (-0.00316662, -0.03437181, -0.00000030),  # link_left_arm_0
         (0.00230621, -0.00039024, 0.00000256, 0.00426418, 0.00000118, 0.00432156)),
    Body(2.27287031, (-0.00307855, 0.00124741, -0.01294324),  # link_left_arm_1
         (0.00388490, -0.00001477, 0.00011465, 0.00447034, 0.00010023, 0.00288341)),
    Body(2.46909439, (0.00115434, -0.00196635, -0.16192524),  # link_left_arm_2
         (0.00980269, 0.00005871, 0.00051888, 0.00924560, -0.00045932, 0.00329867)),
    Body(2.26099493, (-0.01603135, 0.00692891, -0.04549811),  # link_left_arm_3
         (0.00822606, -0.00027620, -0.00156570, 0.00844870, -0.00076157, 0.00236614)),
    Body(0.42508710, (0.00000011, 0.02696036, 0.06182110),  # link_left_arm_4
         (0.00082466, 0.0, 0.0, 0.00075398, 0.00025338, 0.00039794)),
    Body(1.59194395, (0.00318034, 0.00532264, -0.02809655),  # link_left_arm_5
         (0.00256054, 0.00002344, -0.00001563, 0.00257233, -0.00021608, 0.00156092)),
    Body(0.21137279, (-0.00066810, 0.00031708, -0.09636043),  # link_left_arm_6
         (0.00013511, -0.00000242, 0.00000102, 0.00014453, -0.00000094, 0.00025431)),
)

# --- Wrist F/T sensor, end effector and gripper ------------------------------------------
FT_SENSOR_XYZ: Vec3 = (0.0, 0.0, -0.1087)  # m, SDK joints tool_right/tool_left: sensor in link_*_arm_6
EE_XYZ: Vec3 = (0.0, 0.0, -0.0461)  # m, SDK joints FT_Sensor_END_*: gripper mount (ee_*) in the sensor
FT_SENSOR_BODIES: dict[str, Body] = {  # kg, m, kg m^2
    "right": Body(0.49078507, (0.00010423, 0.00108019, -0.01880676),  # SDK link FT_sensor_R
                  (0.00028587, -0.00000146, -0.00000026, 0.00030459, -0.00000772, 0.00036377)),
    "left": Body(0.49078507, (-0.00010423, -0.00108019, -0.01880676),  # SDK link FT_sensor_L
                 (0.00028587, -0.00000146, 0.00000026, 0.00030459, 0.00000772, 0.00036377)),
}
# Gripper housing, carried by ee_right / ee_left (kg, m, kg m^2): SDK links ee_right, ee_left.
GRIPPER_HOUSING = Body(0.46704998, (0.00212703, 0.00000615, -0.04287176),
                       (0.00032067, 0.00002383, -0.00000785, 0.00059559, -0.00000007, 0.00052732))
# One finger (kg, m, kg m^2), in its own frame: SDK links ee_finger_r1/r2/l1/l2.
FINGER = Body(0.03326999, (0.00278346, -0.00000329, -0.02570112),
              (0.00001231, 0.0, -0.00000042, 0.00001066, 0.0, 0.00000224))
# Closed-finger frames in ee_*: (xyz m, yaw rad), SDK joints gripper_finger_*1 and *2. The
# fingers slide apart along ee x, 0.05 m each, and are lumped into one gripper link.
FINGER_FRAMES: tuple[tuple[Vec3, float], ...] = (
    ((0.003, 0.0, -0.073), 0.0),  # gripper_finger_r1 / l1
    ((-0.003, 0.0, -0.073), math.pi),  # gripper_finger_r2 / l2 (SDK: yaw 3.1415926535)
)
# gripper_{side}: finger opening in m along ee x. Range and speed: twice the SDK's per-finger
# 0..0.05 m and 0.05 m/s. Effort: estimate, 100 N; the gripper is driven by a Dynamixel
# XM430-W210 (rby1-dev docs, introduction/options/gripper.md; 3.0 N m stall torque at 12 V per
# ROBOTIS) through an unpublished transmission, taken as a ~30 mm lever. The SDK's 1000 is a
# placeholder. The one gripper link slides by the whole opening where each real finger moves
# half of it the opposite way; with 67 g of fingers that misplaces at most 0.07 N m of gravity.
GRIPPER_JOINT = JointSpec((0.0, 0.0, -0.073), _ZERO, _X, 0.0, 0.1, 0.1, 100.0)

# --- Head: pan (head_0, yaw) and tilt (head_1, pitch) -------------------------------------
HEAD_BASE_XYZ: Vec3 = (0.022, 0.0, 0.120073451525)  # m, SDK joint head_base: link_head_0 in link_torso_5
# SDK joints head_0/head_1: origin (m), axis, lower/upper (rad), velocity (rad/s). Effort:
# estimate, 3.0 N m; the head uses Dynamixel servos (rby1-dev docs, rby1-sdk/models/M.md)
# of an unpublished model, taken as XM430 class (3-4 N m stall). The SDK's 1000 is a placeholder.
HEAD_JOINTS: tuple[JointSpec, ...] = (
    JointSpec((0.0, 0.0, 0.02), _ZERO, _Z, -0.523, 0.523, 3.14, 3.0),  # head_0
    JointSpec(_ZERO, _ZERO, _Y, -0.35, 1.57, 3.14, 3.0),  # head_1
)
# SDK links link_head_0..2 (the pan-tilt brackets): mass (kg), COM (m), inertia (kg m^2).
HEAD_BODIES: tuple[Body, ...] = (
    Body(0.07582110, (-0.00800549, 0.0, -0.01100308),  # link_head_0
         (0.00003307, 0.0, -0.00000290, 0.00002209, 0.0, 0.00003796)),
    Body(0.07450580, (-0.01150679, -0.00114270, -0.00031579),  # link_head_1
         (0.00001850, -0.00000035, 0.00000203, 0.00002451, -0.00000010, 0.00002062)),
    Body(0.03585374, (-0.00081966, 0.00099024, 0.02283704),  # link_head_2
         (0.00002046, 0.00000001, -0.00000027, 0.00001044, 0.00000076, 0.00001291)),
)
# m, SDK's (commented-out) joint head_mount: device mount in link_head_2. The frame keeps
# link_head_2's axes (x looks forward, z up).
HEAD_CAMERA_XYZ: Vec3 = (0.022, 0.0, 0.04)
# Camera payload at head_camera, estimate: the paper's RB-Y1m carries two FLIR Blackfly S
# GigE cameras on the head, ~0.1 kg each with a wide-angle lens, as a solid box
# 0.04 x 0.10 x 0.04 m (x, y, z) centred on the mount. (kg, m)
HEAD_CAMERA_MASS = 0.2
HEAD_CAMERA_BOX: Vec3 = (0.04, 0.10, 0.04)


# --- Geometry helpers ---------------------------------------------------------------------
_MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection in the sagittal (x-z) plane


def _rotation(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed x, y, z axes) as a rotation matrix."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _pose(xyz: Sequence[float], rpy: Sequence[float] = _ZERO) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = _rotation(rpy)
    pose[:3, 3] = xyz
    return pose


def _lump(parts: Sequence[tuple[np.ndarray, Body]]) -> Body:
    """One body equal to rigidly joined `parts` (pose of each part's frame, part)."""
    mass = sum(body.mass for _, body in parts)
    coms = [pose[:3, :3] @ body.com + pose[:3, 3] for pose, body in parts]
    com = sum(body.mass * c for (_, body), c in zip(parts, coms)) / mass
    inertia = np.zeros((3, 3))
    for (pose, body), c in zip(parts, coms):
        rot, d = pose[:3, :3], c - com
        inertia += rot @ body.tensor() @ rot.T + body.mass * (d @ d * np.eye(3) - np.outer(d, d))
    # Rounding at 1e-12 (m, kg m^2) drops round-off such as sin(pi) and any "-0.0".
    com, i = np.round(com, 12) + 0.0, np.round(inertia, 12) + 0.0
    return Body(round(float(mass), 12), tuple(map(float, com)),
                tuple(map(float, (i[0, 0], i[0, 1], i[0, 2], i[1, 1], i[1, 2], i[2, 2]))))


def _box(mass: float, size: Vec3) -> Body:
    x2, y2, z2 = np.square(size)
    ixx, iyy, izz = mass * (y2 + z2) / 12, mass * (x2 + z2) / 12, mass * (x2 + y2) / 12
    return Body(mass, _ZERO, (ixx, 0.0, 0.0, iyy, 0.0, izz))


def _mirrored(spec: JointSpec) -> JointSpec:
    """`spec` reflected in the sagittal plane.

    Reflection turns a rotation about `axis` by q into one about -M axis by q. An axis in
    the plane (x, z), for which -M axis is -axis, is kept and the mirrored joint's angle is
    -q, so the limits swap and change sign; any other axis (y, or the tilted shoulder axis)
    becomes -M axis, with the angle and limits unchanged. Either way this is how the SDK
    writes its left-arm joints.
    """
    axis = np.array(spec.axis)
    reflected = -_MIRROR @ axis
    if np.allclose(reflected, -axis):
        s, mirrored_axis = -1.0, spec.axis
    else:
        s, mirrored_axis = 1.0, tuple(float(a) + 0.0 for a in reflected)  # + 0.0: no "-0.0"
    x, y, z = spec.xyz
    roll, pitch, yaw = spec.rpy
    lower, upper = sorted((s * spec.lower + 0.0, s * spec.upper + 0.0))
    return replace(spec, xyz=(x, 0.0 - y, z), rpy=(0.0 - roll, pitch, 0.0 - yaw), axis=mirrored_axis,
                   lower=lower, upper=upper)


def _check(name: str, body: Body) -> None:
    """Refuse a body that is not physically valid."""
    moments = np.linalg.eigvalsh(body.tensor())
    if body.mass <= 0 or moments.min() <= 0 or 2 * moments.max() > moments.sum() * (1 + 1e-9):
        raise ValueError(f"link {name}: mass {body.mass}, principal moments {moments} are not physical")


# --- URDF assembly ------------------------------------------------------------------------
def _link(name: str, body: Body) -> yourdfpy.Link:
    _check(name, body)
    inertial = yourdfpy.Inertial(origin=_pose(body.com), mass=body.mass, inertia=body.tensor())
    return yourdfpy.Link(name=name, inertial=inertial)


def _moving(name: str, kind: str, parent: str, child: str, spec: JointSpec) -> yourdfpy.Joint:
    limit = yourdfpy.Limit(effort=spec.effort, velocity=spec.velocity, lower=spec.lower, upper=spec.upper)
    return yourdfpy.Joint(name=name, type=kind, parent=parent, child=child,
                          origin=_pose(spec.xyz, spec.rpy), axis=np.array(spec.axis), limit=limit)


def _fixed(name: str, parent: str, child: str, xyz: Vec3) -> yourdfpy.Joint:
    return yourdfpy.Joint(name=name, type="fixed", parent=parent, child=child, origin=_pose(xyz))


def _base_body() -> Body:
    return _lump([(np.eye(4), BASE_BODY)] + [(_pose(xyz), wheel) for xyz, wheel in WHEELS])


def _gripper_body() -> Body:
    """Both fingers, closed, as one body in the gripper joint's frame."""
    frame = _pose(GRIPPER_JOINT.xyz)
    fingers = [(np.linalg.inv(frame) @ _pose(xyz, (0.0, 0.0, yaw)), FINGER) for xyz, yaw in FINGER_FRAMES]
    return _lump(fingers)


def _arm(side: str, links: list[yourdfpy.Link], joints: list[yourdfpy.Joint]) -> None:
    specs = RIGHT_ARM_JOINTS if side == "right" else tuple(map(_mirrored, RIGHT_ARM_JOINTS))
    bodies = RIGHT_ARM_BODIES if side == "right" else LEFT_ARM_BODIES
    parent = "link_torso_5"
    for i, (spec, body) in enumerate(zip(specs, bodies)):
        child = f"link_{side}_arm_{i}"
        links.append(_link(child, body))
        joints.append(_moving(f"{side}_arm_{i}", "revolute", parent, child, spec))
        parent = child
    sensor, ee, fingers = f"ft_sensor_{side}", f"ee_{side}", f"gripper_{side}_fingers"
    links += [_link(sensor, FT_SENSOR_BODIES[side]), _link(ee, GRIPPER_HOUSING),
              _link(fingers, _gripper_body())]
    joints += [
        _fixed(f"ft_sensor_{side}_mount", parent, sensor, FT_SENSOR_XYZ),
        _fixed(f"ee_{side}_mount", sensor, ee, EE_XYZ),
        _moving(f"gripper_{side}", "prismatic", ee, fingers, GRIPPER_JOINT),
    ]


def build_robot() -> yourdfpy.Robot:
    """The RB-Y1m as yourdfpy data classes."""
    links = [_link("base", _base_body())]
    joints: list[yourdfpy.Joint] = []
    parent = "base"
    for i, (spec, body) in enumerate(zip(TORSO_JOINTS, TORSO_BODIES)):
        links.append(_link(f"link_torso_{i}", body))
        joints.append(_moving(f"torso_{i}", "revolute", parent, f"link_torso_{i}", spec))
        parent = f"link_torso_{i}"
    _arm("right", links, joints)
    _arm("left", links, joints)
    links.append(_link("link_head_0", HEAD_BODIES[0]))
    joints.append(_fixed("head_base", "link_torso_5", "link_head_0", HEAD_BASE_XYZ))
    for i, spec in enumerate(HEAD_JOINTS):
        links.append(_link(f"link_head_{i + 1}", HEAD_BODIES[i + 1]))
        joints.append(_moving(f"head_{i}", "revolute", f"link_head_{i}", f"link_head_{i + 1}", spec))
    links.append(_link("head_camera", _box(HEAD_CAMERA_MASS, HEAD_CAMERA_BOX)))
    joints.append(_fixed("head_camera_mount", "link_head_2", "head_camera", HEAD_CAMERA_XYZ))
    return yourdfpy.Robot(name="rby1m", links=links, joints=joints)


def build_urdf() -> str:
    """The RB-Y1m URDF text; the same bytes on every call."""
    urdf = yourdfpy.URDF(robot=build_robot(), build_scene_graph=False, load_meshes=False)
    tree = urdf.write_xml()
    note = f" Generated by modpack.robots.rby1m.urdf_model from {SDK_MODEL}; do not edit. "
    tree.getroot().insert(0, etree.Comment(note))
    return etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode()


def main() -> None:
    sys.stdout.write(build_urdf())


if __name__ == "__main__":
    main()
