"""The MuJoCo follower (`robot.bridge.backend=mujoco`): the bridge's setpoints drive position
servos in a physics simulation; positions, velocities, joint efforts and wrist wrenches are
MuJoCo's. With a task (`task=cloth`, `task=box`) the task's objects are in the world, and
`sim/reset` starts a new seeded episode.

Cameras are drawn by a companion process (`modpack.sim.physics.renderer`), never on the
bridge's loop thread: the follower publishes `sim/state` (qpos, seed) at the renderer's
rate and the renderer rebuilds the same scene to draw it.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from modpack.angles import wrap
from modpack.bridge.follower import Follower, FollowerState, GroupState
from modpack.bus import keys
from modpack.bus.messages import SimReset, SimState
from modpack.runtime import registry
from modpack.sim.physics.scene import SimScene

RENDERER_TARGET = "modpack.sim.physics.renderer:CameraRenderer"
STATE_RATE_FACTOR = 2.0  # sim/state is published at this multiple of the fastest camera's rate
TASK_REPORT_PERIOD = 0.1  # s between task reports (success, object poses) inside sim/state; "" in between
MAX_CATCH_UP = 10  # physics steps one tick may take to catch up with the wall clock after a late tick


def build_task(task_cfg):
    """The task's class instance, or None when no task is configured or it has no simulation."""
    if task_cfg is None or task_cfg.get("name") is None:
        return None
    if task_cfg.name not in registry.tasks.names():
        return None
    return registry.tasks.get(task_cfg.name)(task_cfg)


class MujocoFollower(Follower):
    simulated = True
    publishes = {keys.SIM_STATE: SimState}
    accepts = {keys.SIM_RESET: SimReset}

    @classmethod
    def companions(cls, cfg) -> list[tuple[str, str]]:
        return [("renderer", RENDERER_TARGET)] if len(cfg.robot.cameras) else []

    def start(self) -> None:
        if getattr(self, "scene", None) is None:  # built once; a restart only resets it
            self.task = build_task(self.task_cfg)
            self.scene = SimScene(self.robot_cfg, self.model, self.task)
        self.m, self.d = self.scene.m, self.scene.d
        self.seed, self.split = 0, "demo"
        self._reset(0)
        self.has_base = self.robot_cfg.base is not None
        rates = [float(c.rate_hz) for c in self.robot_cfg.cameras.values()]
        self.state_period = 1.0 / (STATE_RATE_FACTOR * max(rates)) if rates else None
        self._next_state = 0.0
        self._next_report = 0.0
        self._gravity = self.m.opt.gravity.copy()

    def _reset(self, seed: int, split: str = "demo") -> None:
        self.seed, self.split = int(seed), str(split)
        if self.task is not None:
            self.task.reset(self.scene, self.seed, self.split)
        else:
            self.scene.home()
        self._clock = None  # (wall, sim) time pair the simulation is locked to; set on the next read
        self._due: int | None = None  # physics steps the next write takes (tick_time counts them)
        self.dropped_steps = 0  # physics steps skipped because the loop fell more than MAX_CATCH_UP behind

    # -- state
    def read(self, now: float) -> FollowerState:
        d = self.d
        self._now = now
        if self._clock is None:
            self._clock = (now, d.time)
        groups = {}
        for name, g in self.scene.groups.items():
            grip = np.array([self.scene.gripper_opening(name)]) if g.fingers_qpos.size else np.zeros(0)
            groups[name] = GroupState(d.qpos[g.qpos].copy(), d.qvel[g.dof].copy(), d.qfrc_actuator[g.dof].copy(), grip)
        pose = vel = None
        if self.has_base:
            x, y, yaw = d.qpos[self.scene.base_qpos]
            pose = np.array([x, y, wrap(yaw)])
            vx, vy, wz = d.qvel[self.scene.base_dof]
            c, s = np.cos(yaw), np.sin(yaw)
            vel = np.array([c * vx + s * vy, -s * vx + c * vy, wz])
        wrenches = {name: self._wrench(name) for name, g in self.scene.groups.items() if g.force_adr is not None}
        return FollowerState(groups=groups, base_pose=pose, base_velocity=vel, wrenches=wrenches)

    def _wrench(self, name: str) -> np.ndarray:
        """The contact wrench on the gripper (force N, torque N m about the sensor), in the group's
        root frame: the F/T reading with the gripper's own weight taken out, as a tared sensor."""
        g = self.scene.groups[name]
        d = self.d
        site_rot = d.site_xmat[g.ft_site].reshape(3, 3)
        force = site_rot @ d.sensordata[g.force_adr:g.force_adr + 3]  # world frame, parent on child
        torque = site_rot @ d.sensordata[g.torque_adr:g.torque_adr + 3]
        weight = self.m.body_subtreemass[g.gripper_body] * self._gravity
        lever = d.subtree_com[g.gripper_body] - d.site_xpos[g.ft_site]
        contact_force = -force - weight
        contact_torque = -torque - np.array([lever[1] * weight[2] - lever[2] * weight[1],
                                             lever[2] * weight[0] - lever[0] * weight[2],
                                             lever[0] * weight[1] - lever[1] * weight[0]])
        root_rot = d.xmat[g.root_body].reshape(3, 3)
        return np.concatenate([root_rot.T @ contact_force, root_rot.T @ contact_torque])

    # -- motion
    def tick_time(self, elapsed: float) -> float:
        """Simulated time the next write steps (not the wall time that passed: after a tick
        later than MAX_CATCH_UP steps the simulation falls behind the wall clock, and a
        setpoint stepped by wall time would then move faster than the limits in its time)."""
        self._due = self._steps_due()
        return self._due * self.m.opt.timestep

    def write(self, joint_setpoints, gripper_setpoints, base_setpoint, dt: float) -> None:
        d = self.d
        steps, self._due = self._due or self._steps_due(), None
        interval = steps * self.m.opt.timestep  # simulated time until the next write: the setpoints' own velocity is per this
        for name, q in joint_setpoints.items():
            g = self.scene.groups[name]
            d.ctrl[g.velocity_actuators] = (q - d.ctrl[g.actuators]) / interval
            d.ctrl[g.actuators] = q
        for name, opening in gripper_setpoints.items():
            g = self.scene.groups[name]
            if g.finger_actuators.size:
                d.ctrl[g.finger_actuators] = float(opening) / 2
        if base_setpoint is not None and self.has_base:
            yaw = d.qpos[self.scene.base_qpos[2]]
            target = np.asarray(base_setpoint, float).copy()
            target[2] = yaw + wrap(target[2] - yaw)  # the yaw servo turns the short way
            previous = d.ctrl[self.scene.base_actuators].copy()
            previous[2] = target[2] - wrap(target[2] - previous[2])
            d.ctrl[self.scene.base_velocity_actuators] = (target - previous) / interval
            d.ctrl[self.scene.base_actuators] = target
        for _ in range(steps):
            mujoco.mj_step(self.m, d)

    def _steps_due(self) -> int:
        """Physics steps that bring simulated time to the wall clock: one a tick when the loop
        keeps its rate, more after a late tick (real time, not loop time), at least one."""
        wall0, sim0 = self._clock
        behind = (self._now - wall0) - (self.d.time - sim0)
        steps = int(round(behind / self.m.opt.timestep))
        if steps > MAX_CATCH_UP:
            self.dropped_steps += steps - MAX_CATCH_UP
            self._clock = (wall0 + (steps - MAX_CATCH_UP) * self.m.opt.timestep, sim0)
            steps = MAX_CATCH_UP
        return max(steps, 1)

    # -- companions
    def messages(self, now: float) -> list[tuple[str, object]]:
        if self.state_period is None or now < self._next_state:
            return []
        self._next_state = max(self._next_state + self.state_period, now)
        mocap = np.concatenate([self.d.mocap_pos, self.d.mocap_quat], axis=1) if self.m.nmocap else np.zeros((0, 7))
        report = ""
        if self.task is not None and now >= self._next_report:
            report = self.task.report(self.scene)
            self._next_report = max(self._next_report + TASK_REPORT_PERIOD, now)
        return [(keys.SIM_STATE, SimState(seed=self.seed, split=self.split, sim_time=float(self.d.time), qpos=self.d.qpos.copy(),
                                          mocap=mocap, task=report, stamp=time.monotonic()))]

    def handle(self, key: str, msg) -> bool:
        if key == keys.SIM_RESET:
            self._reset(int(msg.seed), "rollout" if msg.split == "rollout" else "demo")
            self._next_state = self._next_report = 0.0
            return True
        return False

    def stop(self) -> None:
        """Hold where it is: every servo's target becomes the measured position."""
        d = self.d
        for g in self.scene.groups.values():
            d.ctrl[g.actuators] = d.qpos[g.qpos]
            d.ctrl[g.velocity_actuators] = 0.0
        if self.has_base:
            d.ctrl[self.scene.base_actuators] = d.qpos[self.scene.base_qpos]
            d.ctrl[self.scene.base_velocity_actuators] = 0.0
