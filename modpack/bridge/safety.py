"""The bridge's safety layer: every command passes here, whatever sent it.

- A command with a non-finite value or the wrong shape is rejected whole (counted, reason kept).
- Joint targets are clamped to the joint limits (URDF narrowed by config); gripper targets
  to the gripper range; a base target to `max_target_distance` from the base.
- A command that is replayed, out of order, stale or from a second sender is rejected
  (modpack.bridge.freshness: its age is measured without trusting the other machine's clock).
- A stream with no command for `command_timeout` (by arrival time, so clocks of other
  machines do not matter) holds: its target becomes the point where it can stop.
- Each tick, the setpoint moves toward the target under velocity and acceleration limits,
  stepped by the time that really passed since the last tick (a late loop does not slow the
  robot down; one step covers at most `max_lead` of time), and never more than `max_lead` of
  maximum velocity away from the measured state: a blocked follower's servo sees a bounded
  error, and a follower that trails its setpoint by less than `max_lead` at full speed (every
  position servo trails by some) moves at full speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modpack.angles import wrap
from modpack.bridge.freshness import CommandFreshness
from modpack.bus.messages import BaseCommand, JointCommand
from modpack.robots.model import JointGroup


@dataclass
class GateCounters:
    accepted: int = 0
    rejected: int = 0
    clamped: int = 0
    last_reject: str = ""

    def reject(self, reason: str) -> bool:
        """Count a rejected command and keep why; False, for `offer` to return."""
        self.rejected += 1
        self.last_reject = reason
        return False


@dataclass
class _Target:
    value: np.ndarray
    arrival: float


def stopping_point(position: np.ndarray, velocity: np.ndarray, max_acceleration: np.ndarray) -> np.ndarray:
    """Where a setpoint moving at `velocity` stops when braking at `max_acceleration`."""
    return position + velocity * np.abs(velocity) / (2.0 * max_acceleration)


class TrajectoryLimiter:
    """Moves a setpoint toward a target under per-axis velocity and acceleration limits,
    braking in time (v <= sqrt(2 a d)) so it never overshoots a fixed target."""

    def __init__(self, max_velocity: np.ndarray, max_acceleration: np.ndarray):
        self.vmax = np.asarray(max_velocity, float)
        self.amax = np.asarray(max_acceleration, float)
        self.velocity = np.zeros_like(self.vmax)

    def reset(self) -> None:
        self.velocity[:] = 0.0

    def step(self, setpoint: np.ndarray, error: np.ndarray, dt: float) -> np.ndarray:
        """`error` is target - setpoint (already wrapped for angles); returns the new setpoint."""
        distance = np.abs(error)
        # Largest speed from which braking at amax, one step of dt at a time, stops at the
        # target: the discrete-time form of v = sqrt(2 a d).
        half = 0.5 * self.amax * dt
        braking_speed = np.sqrt(2.0 * self.amax * distance + half * half) - half
        desired = np.sign(error) * np.minimum(self.vmax, braking_speed)
        # Do not step past the target in one tick.
        desired = np.where(distance < np.abs(desired) * dt, error / dt, desired)
        dv = np.clip(desired - self.velocity, -self.amax * dt, self.amax * dt)
        self.velocity = np.clip(self.velocity + dv, -self.vmax, self.vmax)
        return setpoint + self.velocity * dt


class JointCommandGate:
    """Checks, clamps and step-limits the commands of one joint group."""

    def __init__(self, group: JointGroup, timeout: float, max_lead: float):
        self.group = group
        self.timeout = timeout
        self.max_lead = max_lead  # s at maximum velocity: the setpoint's bound around the measured state
        self.freshness = CommandFreshness(timeout)
        self.counters = GateCounters()
        self._target: _Target | None = None
        self._gripper: _Target | None = None
        self.holding = False
        self.limiter = TrajectoryLimiter(group.max_velocity, group.max_acceleration)
        self.gripper_velocity = 0.0

    def offer(self, msg: JointCommand, now: float) -> bool:
        """Take a command if it is safe to; returns whether it was accepted."""
        stale = self.freshness.check(msg.source, msg.seq, msg.stamp, now)
        if stale:
            return self.counters.reject(stale)
        g = self.group
        position = np.asarray(msg.position, dtype=float)
        gripper = np.asarray(msg.gripper, dtype=float)
        n_grip = 0 if g.gripper_range is None else 1
        if position.shape != (g.dof,) or gripper.shape not in ((0,), (n_grip,)):
            return self.counters.reject(f"shape {position.shape}+{gripper.shape}, expected ({g.dof},)+({n_grip},)")
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(gripper))):
            return self.counters.reject("non-finite value")
        clamped = g.clamp(position)
        if np.any(clamped != position):
            self.counters.clamped += 1
        self._target = _Target(clamped, now)
        if gripper.size and g.gripper_range is not None:
            lo, hi = g.gripper_range
            self._gripper = _Target(np.clip(gripper, lo, hi), now)
        self.counters.accepted += 1
        return True

    def setpoint(self, previous: np.ndarray, measured: np.ndarray, now: float, dt: float) -> np.ndarray:
        """This tick's joint setpoint, from the previous one and the measured position."""
        g = self.group
        target = self._target
        fresh = target is not None and now - target.arrival <= self.timeout
        if not fresh:
            if not self.holding:
                hold = g.clamp(stopping_point(previous, self.limiter.velocity, g.max_acceleration))
                self._target = _Target(hold, now - self.timeout - 1.0)
                self.holding = True
            target = self._target
        else:
            self.holding = False
        new = self.limiter.step(previous, target.value - previous, dt)
        lead = g.max_velocity * self.max_lead
        new = g.clamp(np.clip(new, measured - lead, measured + lead))
        self.limiter.velocity = (new - previous) / dt  # what was actually commanded
        return new

    def forget_targets(self) -> None:
        """The world moved under the follower (a simulated reset put it home): drop the target
        and the hold taken before, and the limiter's speed, so the next tick holds where the
        robot is now. A kept hold drove the robot back toward its pre-reset pose. Replay and
        order checks (`freshness`) are kept: they are about the sender, not the world."""
        self._target = self._gripper = None
        self.holding = False
        self.limiter.reset()
        self.gripper_velocity = 0.0

    def gripper_setpoint(self, previous: float, now: float, dt: float) -> float:
        g = self.group
        if g.gripper_range is None:
            return previous
        target = self._gripper
        if target is None or now - target.arrival > self.timeout:
            return previous
        step = float(np.clip(target.value[0] - previous, -g.gripper_max_velocity * dt, g.gripper_max_velocity * dt))
        return float(np.clip(previous + step, *g.gripper_range))

    def state(self) -> str:
        if self._target is None:
            return "waiting"
        return "holding" if self.holding else "tracking"


class BaseCommandGate:
    """Checks, clamps and step-limits absolute base targets (x, y, yaw in the odometry frame)."""

    def __init__(self, base_cfg, timeout: float, max_lead: float):
        self.timeout = timeout
        self.max_lead = max_lead  # s at maximum speed: the setpoint's bound around the measured pose
        self.freshness = CommandFreshness(timeout)
        self.max_distance = float(base_cfg.max_target_distance)
        self.counters = GateCounters()
        self._target: _Target | None = None
        self.holding = False
        vmax = np.array([base_cfg.max_linear_velocity] * 2 + [base_cfg.max_angular_velocity])
        amax = np.array([base_cfg.max_linear_acceleration] * 2 + [base_cfg.max_angular_acceleration])
        self.vmax, self.amax = vmax, amax
        self.limiter = TrajectoryLimiter(vmax, amax)

    def forget_targets(self) -> None:
        """As JointCommandGate.forget_targets: after a simulated reset the base holds at its new
        start pose, not at the target or hold it had before (the world's odometry moved)."""
        self._target = None
        self.holding = False
        self.limiter.reset()

    def offer(self, msg: BaseCommand, pose: np.ndarray, now: float) -> bool:
        stale = self.freshness.check(msg.source, msg.seq, msg.stamp, now)
        if stale:
            return self.counters.reject(stale)
        target = np.array([msg.x, msg.y, msg.yaw], dtype=float)
        if not np.all(np.isfinite(target)):
            return self.counters.reject("non-finite value")
        offset = target[:2] - pose[:2]
        distance = float(np.hypot(*offset))
        if distance > self.max_distance:
            target[:2] = pose[:2] + offset * (self.max_distance / distance)
            self.counters.clamped += 1
        target[2] = wrap(target[2])
        self._target = _Target(target, now)
        self.counters.accepted += 1
        return True

    def setpoint(self, previous: np.ndarray, measured: np.ndarray, now: float, dt: float) -> np.ndarray:
        target = self._target
        if target is None or now - target.arrival > self.timeout:
            if not self.holding:
                hold = stopping_point(previous, self.limiter.velocity, self.amax)
                self._target = _Target(hold, now - self.timeout - 1.0)
                self.holding = True
            target = self._target
        else:
            self.holding = False
        error = target.value - previous
        error[2] = wrap(error[2])
        new = self.limiter.step(previous, error, dt)
        # The planar speed limit is on the norm of (vx, vy), not per axis.
        v = self.limiter.velocity
        speed = float(np.hypot(v[0], v[1]))
        if speed > self.vmax[0]:
            v[:2] *= self.vmax[0] / speed
            new[:2] = previous[:2] + v[:2] * dt
        # At most max_lead of maximum speed from the measured pose: planar by the norm (a
        # per-axis clip let a lagging base get sqrt(2) times the bound on a diagonal), yaw on its own.
        step = new - measured
        step[2] = wrap(step[2])
        planar = float(np.hypot(step[0], step[1]))
        lead = self.vmax * self.max_lead
        if planar > lead[0]:
            step[:2] *= lead[0] / planar
        step[2] = float(np.clip(step[2], -lead[2], lead[2]))
        new = measured + step
        moved = new - previous
        moved[2] = wrap(moved[2])
        self.limiter.velocity = moved / dt  # what was actually commanded (a hold stops from it)
        new[2] = wrap(new[2])
        return new

    def state(self) -> str:
        if self._target is None:
            return "waiting"
        return "holding" if self.holding else "tracking"
