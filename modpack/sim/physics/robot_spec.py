"""The robot as a MuJoCo model, built from the same pinocchio models the bridge uses.

Each kinematic instance of `RobotModel` (arx5: three X5 arms; rby1m: one tree) is mounted
on a base body that slides in x and y and turns in yaw (the holonomic base). Bodies,
joint axes, limits and inertials are pinocchio's reading of the URDF (fixed links merged
into their parents, as the dynamics sees them); URDF frames become sites. Neither URDF
ships meshes, so each link gets capsules from its joint to its children's joints, and each
arm a two-finger parallel gripper at its end-effector frame. Joints are position
servos with gravity compensation routed through the actuators (so the measured effort
includes the gravity load, as a real arm's does) and force limits from the URDF.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from modpack.robots.model import JointGroup, RobotModel

ROBOT_CONTYPE = 2  # robot geoms collide with the world (conaffinity 1) but not with each other
ROBOT_CONAFFINITY = 0
WORLD_CONTYPE = 1
WORLD_CONAFFINITY = 1 | ROBOT_CONTYPE
ARMATURE = 0.05  # kg m^2, reflected rotor inertia of each geared joint (stiff, stable servos)
SERVO_HZ = 20.0  # Hz, natural frequency of each joint's position servo
FINGER_MASS = 0.05  # kg per finger
TIMESTEP_FLOOR = 0.002  # s, the physics step the stops are tuned for (scene.TIMESTEP)
BASE_SERVO_HZ = 5.0  # Hz, natural frequency of the base's x, y, yaw servos


@dataclass(frozen=True)
class RobotLook:
    """Sizes of the geometry that stands in for the missing meshes."""

    link_radius: float = 0.03  # m, capsule radius of the arm links
    chassis: tuple[float, float, float] = (0.5, 0.5, 0.3)  # m, base box (length, width, height)
    chassis_mass: float = 30.0  # kg, when no URDF carries the base's inertia
    finger_length: float = 0.05  # m, along the tool axis
    finger_height: float = 0.03  # m, across the closing direction
    finger_thickness: float = 0.01  # m, along the closing direction


@dataclass
class GroupLayout:
    """Names in the MuJoCo model that belong to one joint group."""

    joints: list[str]
    actuators: list[str]
    ee_site: str | None = None
    root_body: str | None = None
    fingers: list[str] = field(default_factory=list)  # finger slide joints (each opens by half the gripper opening)
    finger_actuators: list[str] = field(default_factory=list)
    gripper_body: str | None = None
    force_sensor: str | None = None
    torque_sensor: str | None = None


@dataclass
class RobotLayout:
    base_joints: list[str]  # x, y, yaw
    base_actuators: list[str]
    base_body: str
    groups: dict[str, GroupLayout]
    mount_bodies: dict[str, str]  # camera mount ("base" or a group) -> body name carrying it
    tool_axes: dict[str, np.ndarray]  # group -> tool axis in its ee site frame
    robot_bodies: list[str] = field(default_factory=list)


def _quat(rotation: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return [w, x, y, z]


def _joint_axis(model: pin.Model, jid: int) -> tuple[str, np.ndarray]:
    """('hinge' | 'slide', unit axis in the joint frame) of a 1-DoF pinocchio joint."""
    joint = model.joints[jid]
    name = joint.shortname()
    kind = "slide" if "Prismatic" in name or name.startswith("JointModelP") else "hinge"
    axis = {"X": [1.0, 0, 0], "Y": [0, 1.0, 0], "Z": [0, 0, 1.0]}.get(name[-1])
    if axis is None:
        axis = np.asarray(joint.extract().axis, float)
    return kind, np.asarray(axis, float)


def _servo_gains(inertia: float, hz: float) -> tuple[float, float]:
    """kp, kv of a critically damped position servo at `hz` on `inertia`."""
    w = 2 * np.pi * hz
    return inertia * w * w, 2 * inertia * w


def _add_servo(spec: mujoco.MjSpec, name: str, joint: str, kp: float, kv: float, lo: float | None, hi: float | None,
               force: float | None) -> None:
    """A PD servo with a velocity reference, as a robot's joint controller runs it:
    kp (q_ref - q) + kv (v_ref - v), as two actuators (`name`: position, ctrl q_ref;
    `name/v`: velocity, ctrl v_ref) that MuJoCo integrates implicitly. Following a ramp it
    has no steady lag; its lag while accelerating (gravity, contact) stays well inside the
    bridge's bound (a setpoint at most robot.bridge.max_lead of maximum speed from the
    measured position)."""
    act = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=kp, kv=0.0)
    if lo is not None:
        act.ctrlrange = [lo, hi]
        act.ctrllimited = True
    damper = spec.add_actuator(name=f"{name}/v", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    damper.set_to_velocity(kv=kv)
    damper.ctrllimited = False
    if force is not None and np.isfinite(force) and force > 0:
        for a in (act, damper):
            a.forcerange = [-force, force]
            a.forcelimited = True


def _tool_axis(model: pin.Model, ee_frame: pin.Frame) -> np.ndarray:
    """The direction from the last joint to the end effector, in the ee frame (the way the tool points)."""
    offset = ee_frame.placement.translation
    if np.linalg.norm(offset) < 1e-6:
        return np.array([0.0, 0.0, 1.0])
    return ee_frame.placement.rotation.T @ (offset / np.linalg.norm(offset))


class RobotSpecBuilder:
    """Adds one configured robot to an MjSpec; `layout` says where each group landed."""

    def __init__(self, robot_cfg, model: RobotModel, look: RobotLook | None = None):
        self.cfg = robot_cfg
        self.model = model
        self.look = look or RobotLook()

    def build(self, spec: mujoco.MjSpec) -> RobotLayout:
        look = self.look
        spec.compiler.degree = False  # joint ranges in rad, as everywhere else
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        base = spec.worldbody.add_body(name="base")
        base_joints = []
        for name, kind, axis in (("base_x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
                                 ("base_y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
                                 ("base_yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1])):
            j = base.add_joint(name=name, type=kind, axis=axis)
            base_joints.append(name)
        L, W, H = look.chassis
        base.add_geom(name="chassis", type=mujoco.mjtGeom.mjGEOM_BOX, size=[L / 2, W / 2, H / 2 - 0.005],
                      pos=[0, 0, H / 2 + 0.01], rgba=[0.25, 0.25, 0.28, 1], contype=ROBOT_CONTYPE,
                      conaffinity=ROBOT_CONAFFINITY, mass=look.chassis_mass)
        self._column(base)
        groups: dict[str, GroupLayout] = {}
        tool_axes: dict[str, np.ndarray] = {}
        robot_bodies = ["base"]
        joint_to_group = {}
        for gname, group in self.model.groups.items():
            for jname in group.joint_names:
                joint_to_group[(id(group.instance), jname)] = gname
        for k, inst in enumerate(self.model.instances.values()):
            members = [g for g in self.model.groups.values() if g.instance is inst]
            prefix = f"{members[0].name}/" if len(members) == 1 else f"i{k}/"
            root = base.add_body(name=f"{prefix}root", pos=list(inst.mount.translation), quat=_quat(inst.mount.rotation))
            if inst.model.inertias[0].mass > 1.0:  # the URDF's root link is the base itself (rby1m)
                base.first_geom().mass = 0.0
                self._inertial(root, inst.model.inertias[0])
            robot_bodies.append(root.name)
            bodies = {0: root}
            for jid in range(1, inst.model.njoints):
                parent = bodies[inst.model.parents[jid]]
                placement = inst.model.jointPlacements[jid]
                jname = inst.model.names[jid]
                body = parent.add_body(name=f"{prefix}{jname}", pos=list(placement.translation),
                                       quat=_quat(placement.rotation))
                body.gravcomp = 1.0
                self._inertial(body, inst.model.inertias[jid])
                bodies[jid] = body
                robot_bodies.append(body.name)
                gname = joint_to_group.get((id(inst), jname))
                if gname is None:
                    continue  # a URDF joint no group commands (rby1m's one-coordinate gripper): welded
                kind, axis = _joint_axis(inst.model, jid)
                j = body.add_joint(name=f"{prefix}{jname}", axis=list(axis),
                                   type=mujoco.mjtJoint.mjJNT_SLIDE if kind == "slide" else mujoco.mjtJoint.mjJNT_HINGE)
                group = self.model.groups[gname]
                i = group.joint_names.index(jname)
                j.range = [float(group.lower[i]), float(group.upper[i])]
                j.limited = True
                j.armature = ARMATURE
                j.solref_limit = [2 * TIMESTEP_FLOOR, 1.0]  # as stiff a joint stop as the step allows
                j.actgravcomp = True
            self._link_geometry(inst, bodies)
            for gname in (g.name for g in members):
                groups[gname], axis = self._group_layout(spec, inst, bodies, prefix, self.model.groups[gname])
                if axis is not None:
                    tool_axes[gname] = axis
            robot_bodies += [b.name for b in self._descendants(bodies[0]) if b.name not in robot_bodies]
        base_acts = self._base_servos(spec, base_joints)
        mounts = {"base": "base"}
        for gname, layout in groups.items():
            if layout.gripper_body is not None:
                mounts[gname] = layout.gripper_body
            elif layout.ee_site is not None:
                mounts[gname] = spec.site(layout.ee_site).parent.name
        return RobotLayout(base_joints=base_joints, base_actuators=base_acts, base_body="base", groups=groups,
                           mount_bodies=mounts, tool_axes=tool_axes, robot_bodies=robot_bodies)

    # -- pieces
    def _column(self, base) -> None:
        """A mast from the chassis to the highest mount, so arms do not float."""
        mounts = [inst.mount.translation for inst in self.model.instances.values()]
        top = max(float(m[2]) for m in mounts)
        chassis_top = self.look.chassis[2]
        if top > chassis_top + 0.05:
            x = float(np.mean([m[0] for m in mounts])) - 0.05
            style = dict(rgba=[0.3, 0.3, 0.33, 1], contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, mass=0.0)
            base.add_geom(name="mast", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.04, 0.06, (top - chassis_top) / 2],
                          pos=[x, 0, (top + chassis_top) / 2], **style)
            for k, m in enumerate(mounts):  # a bracket from the mast to each arm's mount
                if np.hypot(m[0] - x, m[1]) > 0.07:
                    base.add_geom(name=f"bracket{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.025, 0, 0],
                                  fromto=[x, 0, float(m[2]) - 0.02, float(m[0]), float(m[1]), float(m[2]) - 0.02], **style)

    @staticmethod
    def _inertial(body, inertia: pin.Inertia) -> None:
        mass = max(float(inertia.mass), 1e-3)
        I = np.asarray(inertia.inertia, float)
        if not np.all(np.linalg.eigvalsh(I) > 1e-8):
            I = I + np.eye(3) * 1e-6
        body.explicitinertial = True
        body.mass = mass
        body.ipos = list(inertia.lever)
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]

    def _link_geometry(self, inst, bodies) -> None:
        """Capsules from each joint to its children (joints and frames), coloured per link."""
        model = inst.model
        r = self.look.link_radius
        ends: dict[int, list[np.ndarray]] = {jid: [] for jid in bodies}
        for jid in range(1, model.njoints):
            ends[model.parents[jid]].append(np.asarray(model.jointPlacements[jid].translation))
        palm = {}  # joint -> how far its link may reach before the gripper's fingers
        for g in self.model.groups.values():
            if g.instance is inst and g.ee_frame_id is not None and g.gripper_range is not None:
                frame = model.frames[g.ee_frame_id]
                palm[frame.parentJoint] = max(np.linalg.norm(frame.placement.translation) - self.look.finger_length - 0.02, 0.0)
        for frame in model.frames:
            if frame.parentJoint > 0 and frame.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME):
                end = np.asarray(frame.placement.translation, float)
                reach = palm.get(frame.parentJoint)
                if reach is not None and np.linalg.norm(end) > reach:  # stop at the palm: the fingers close on what is between them
                    end = end * reach / np.linalg.norm(end)
                ends[frame.parentJoint].append(end)
        for jid, body in bodies.items():
            if jid == 0:
                continue
            shade = 0.55 + 0.35 * (jid % 2)
            drawn = False
            for end in ends[jid]:
                if np.linalg.norm(end) < 0.01:
                    continue
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end], size=[r, 0, 0],
                              rgba=[shade, shade, shade * 1.05, 1], contype=ROBOT_CONTYPE,
                              conaffinity=ROBOT_CONAFFINITY, mass=0.0)
                drawn = True
            if not drawn:
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], rgba=[shade, shade, shade, 1],
                              contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, mass=0.0)

    @staticmethod
    def _descendants(body):
        out = []
        child = body.first_body()
        while child is not None:
            out.append(child)
            out += RobotSpecBuilder._descendants(child)
            child = body.next_body(child)
        return out

    def _group_layout(self, spec, inst, bodies, prefix: str, group: JointGroup):
        model = inst.model
        joints = [f"{prefix}{j}" for j in group.joint_names]
        acts = []
        data = model.createData()
        q = pin.neutral(model)
        q[group.q_index] = group.home
        M = pin.crba(model, data, q)
        for i, (jname, vi) in enumerate(zip(group.joint_names, group.v_index)):
            inertia = float(M[vi, vi]) + ARMATURE
            kp, kv = _servo_gains(inertia, SERVO_HZ)
            jid = model.getJointId(jname)
            name = f"{prefix}{jname}/servo"
            _add_servo(spec, name, f"{prefix}{jname}", kp, kv, float(group.lower[i]), float(group.upper[i]),
                       float(model.effortLimit[model.joints[jid].idx_v]))
            acts.append(name)
        layout = GroupLayout(joints=joints, actuators=acts)
        first = model.getJointId(group.joint_names[0])
        layout.root_body = bodies[model.parents[first]].name
        if group.ee_frame_id is None:
            return layout, None
        frame = model.frames[group.ee_frame_id]
        holder = bodies[frame.parentJoint]
        site = holder.add_site(name=f"{group.name}/ee", pos=list(frame.placement.translation),
                               quat=_quat(frame.placement.rotation), size=[0.005, 0, 0])
        layout.ee_site = site.name
        axis = _tool_axis(model, frame)
        if group.gripper_range is not None:
            self._gripper(spec, holder, frame, axis, group, layout)
        return layout, axis

    def _gripper(self, spec, holder, frame, axis: np.ndarray, group: JointGroup, layout: GroupLayout) -> None:
        """A wrist body at the ee frame (the F/T sensor sits between it and the arm) with two
        fingers that slide apart along the ee frame's closing axis."""
        look = self.look
        wrist = holder.add_body(name=f"{group.name}/gripper", pos=list(frame.placement.translation),
                                quat=_quat(frame.placement.rotation))
        wrist.gravcomp = 1.0
        wrist.explicitinertial = True
        wrist.mass = 0.2
        wrist.ipos = list(-axis * 0.03)
        wrist.fullinertia = [2e-4, 2e-4, 2e-4, 0, 0, 0]
        wrist.add_site(name=f"{group.name}/ft", size=[0.004, 0, 0])
        closing = np.array([0.0, 1.0, 0.0]) if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        closing = closing - axis * (closing @ axis)
        closing /= np.linalg.norm(closing)
        across = np.cross(axis, closing)
        lo, hi = group.gripper_range
        palm = -axis * (look.finger_length + 0.01)
        wrist.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(palm), quat=_quat(np.column_stack([axis, closing, across])),
                       size=[0.01, hi / 2 + look.finger_thickness + 0.005, look.finger_height / 2],
                       rgba=[0.2, 0.2, 0.2, 1], contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, mass=0.0)
        frame_rot = np.column_stack([axis, closing, across])
        for side, sign in (("a", 1.0), ("b", -1.0)):
            finger = wrist.add_body(name=f"{group.name}/finger_{side}", pos=list(-axis * look.finger_length / 2))
            finger.gravcomp = 1.0
            jname = f"{group.name}/finger_{side}"
            j = finger.add_joint(name=jname, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(sign * closing))
            j.range = [lo / 2, hi / 2]
            j.limited = True
            j.armature = 0.01
            j.actgravcomp = True
            finger.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(sign * closing * look.finger_thickness / 2),
                            quat=_quat(frame_rot),
                            size=[look.finger_length / 2, look.finger_thickness / 2, look.finger_height / 2],
                            rgba=[0.85, 0.45, 0.1, 1], contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY,
                            mass=FINGER_MASS, friction=[1.5, 0.02, 0.002], condim=4, solref=[0.004, 1.0])
            kp, kv = _servo_gains(FINGER_MASS + 0.01, 15.0)
            name = f"{jname}/servo"
            # The fingers squeeze with up to 40 N each: a closed grip holds a box of a few kg by friction.
            _add_servo(spec, name, jname, kp, kv, lo / 2, hi / 2, 40.0)
            layout.fingers.append(jname)
            layout.finger_actuators.append(name)
        layout.gripper_body = wrist.name
        if self.cfg.groups[group.name].wrench_sensor:
            spec.add_sensor(name=f"{group.name}/force", type=mujoco.mjtSensor.mjSENS_FORCE,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{group.name}/ft")
            spec.add_sensor(name=f"{group.name}/torque", type=mujoco.mjtSensor.mjSENS_TORQUE,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{group.name}/ft")
            layout.force_sensor = f"{group.name}/force"
            layout.torque_sensor = f"{group.name}/torque"

    def _base_servos(self, spec, joints: list[str]) -> list[str]:
        models = [inst.model for inst in self.model.instances.values()]
        mass = sum(float(m.inertias[0].mass) for m in models if m.inertias[0].mass > 1.0) or self.look.chassis_mass
        mass += sum(float(sum(inert.mass for inert in m.inertias[1:])) for m in models)
        L, W, _ = self.look.chassis
        yaw_inertia = mass * (L * L + W * W) / 12
        names = []
        for jname, inertia in zip(joints, (mass, mass, yaw_inertia)):
            kp, kv = _servo_gains(inertia, BASE_SERVO_HZ)
            name = f"{jname}/servo"
            _add_servo(spec, name, jname, kp, kv, None, None, None)  # yaw is unwrapped by the follower
            names.append(name)
        return names
