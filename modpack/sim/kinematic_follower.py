"""A kinematic simulated follower: joints and base go exactly where the bridge's (already
velocity- and acceleration-limited) setpoints say; efforts are the static gravity torque
minus the virtual contacts' reaction; wrenches come from spring-plane contacts; cameras
render a synthetic scene that pans with the camera mount."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from modpack.bridge.follower import CameraImage, Follower, FollowerState, GroupState
from modpack.sim.camera import SyntheticCamera
from modpack.sim.contacts import SpringPlane


class KinematicFollower(Follower):
    simulated = True
    def start(self) -> None:
        cfg = self.robot_cfg
        self.q = {name: g.home.copy() for name, g in self.model.groups.items()}
        self.dq = {name: np.zeros(g.dof) for name, g in self.model.groups.items()}
        self.gripper = {name: g.gripper_home for name, g in self.model.groups.items() if g.gripper_home is not None}
        self.has_base = cfg.base is not None
        self.base_pose = np.asarray(cfg.base.home, float) if self.has_base else None
        self.base_velocity = np.zeros(3) if self.has_base else None
        self.contacts: dict[str, list[SpringPlane]] = {}
        for c in cfg.contacts:
            self.contacts.setdefault(c.group, []).append(SpringPlane(c.point, c.normal, c.stiffness, c.damping))
        self.wrench_groups = [name for name, g in cfg.groups.items() if g.wrench_sensor]
        self._ee_prev = {name: None for name in self.wrench_groups}
        self._dt = 1.0 / float(cfg.bridge.rate_hz)
        self.cameras = {
            name: (SyntheticCamera(c.width, c.height, seed=i, depth=c.depth), 1.0 / c.rate_hz, c.mount)
            for i, (name, c) in enumerate(cfg.cameras.items())
        }
        self._next_capture = {name: 0.0 for name in self.cameras}
        self.model.update()

    # -- state
    def _wrench(self, group: str) -> np.ndarray:
        """Contact force on the group's end effector, in the group's root frame, at the ee point."""
        ee = self.model.ee_pose(group)
        prev = self._ee_prev[group]
        velocity = np.zeros(3) if prev is None else (ee.translation - prev) / self._dt
        self._ee_prev[group] = ee.translation.copy()
        force = np.zeros(3)
        for plane in self.contacts.get(group, []):
            force += plane.force(ee.translation, velocity)
        root = self.model.root_pose(group)
        return np.concatenate([root.rotation.T @ force, np.zeros(3)])

    def read(self, now: float) -> FollowerState:
        wrenches = {name: self._wrench(name) for name in self.wrench_groups}
        groups = {}
        for name, g in self.model.groups.items():
            effort = self.model.gravity(name)
            if name in wrenches and g.ee_frame_id is not None:
                root = self.model.root_pose(name)
                force_base = root.rotation @ wrenches[name][:3]
                effort = effort - self.model.ee_jacobian(name)[:3].T @ (self._to_urdf_root(name) @ force_base)
            grip = np.array([self.gripper[name]]) if name in self.gripper else np.zeros(0)
            groups[name] = GroupState(self.q[name].copy(), self.dq[name].copy(), effort, grip)
        return FollowerState(
            groups=groups,
            base_pose=None if self.base_pose is None else self.base_pose.copy(),
            base_velocity=None if self.base_velocity is None else self.base_velocity.copy(),
            wrenches=wrenches,
        )

    def _to_urdf_root(self, group: str) -> np.ndarray:
        """Rotation from the base frame to the group's URDF root frame (the Jacobian's frame)."""
        return self.model.groups[group].instance.mount.rotation.T

    # -- motion
    def write(self, joint_setpoints, gripper_setpoints, base_setpoint, dt: float) -> None:
        for name, q in joint_setpoints.items():
            self.dq[name] = (q - self.q[name]) / dt
            self.q[name] = q.copy()
            self.model.set_positions(name, q)
        for name, opening in gripper_setpoints.items():
            self.gripper[name] = float(opening)
        if base_setpoint is not None and self.base_pose is not None:
            delta = base_setpoint - self.base_pose
            delta[2] = (delta[2] + np.pi) % (2 * np.pi) - np.pi
            c, s = np.cos(self.base_pose[2]), np.sin(self.base_pose[2])
            self.base_velocity = np.array([c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1], delta[2]]) / dt
            self.base_pose = base_setpoint.copy()
        self.model.update()

    # -- cameras
    def camera_images(self, now: float) -> list[CameraImage]:
        """At most one image a tick (the most overdue camera), to spread the rendering cost."""
        due = [name for name, t in self._next_capture.items() if now >= t]
        if not due:
            return []
        name = min(due, key=lambda n: self._next_capture[n])
        camera, period, mount = self.cameras[name]
        self._next_capture[name] = max(self._next_capture[name] + period, now)
        yaw, pitch = self._view_direction(mount)
        image = camera.render(yaw, pitch)
        return [CameraImage(name, now, image, camera.render_depth(yaw, pitch) if camera.depth else None)]

    def _view_direction(self, mount: str) -> tuple[float, float]:
        yaw = 0.0 if self.base_pose is None else float(self.base_pose[2])
        pitch = 0.0
        if mount != "base" and self.model.groups[mount].ee_frame_id is not None:
            z_yaw, y_pitch, _ = Rotation.from_matrix(self.model.ee_pose(mount).rotation).as_euler("ZYX")
            yaw += float(z_yaw)
            pitch = float(-y_pitch)
        return yaw, pitch

    def stop(self) -> None:
        for name in self.dq:
            self.dq[name][:] = 0.0
        if self.base_velocity is not None:
            self.base_velocity[:] = 0.0
