"""One tick of the head module without the bus: headset pose + base pose + measured neck ->
neck command, with engage, hold and re-engage.

- No fresh pose (none yet, or the newest is older than `timeout`): the neck holds. On the
  way into a hold the target is latched where the neck can stop (measured position plus its
  braking distance at the group's acceleration limit), so it comes to rest without going back.
- The first pose, or the first after a gap in the stream longer than `reengage_after`,
  engages: T_s is that pose and T_init the camera's world pose where the neck holds (measured
  neck, base), so the first command is where the neck already is. A shorter gap keeps the
  reference: the neck picks up where
  the head is now (the bridge's limits slew it there), so the camera stays aligned with the
  head. Re-referencing after every hiccup drifted it: each pose that ends a gap is the one
  most delayed in transit, and the protocol carries no capture time, so pairing it with the
  base at its arrival baked the base's motion during that delay into every later target (a
  loaded host: 12 mm while walking), and a head turning through a gap shifted the camera's
  yaw for good (0.12 rad).
- A pose after a tracking jump of the headset or a new stream (a new HeadPose.epoch:
  head_jump.py) engages again where the neck can stop; after an odometry jump of the base
  (`rereference`) at the measured neck, since the reset moved it.
- Otherwise T_neck = mapping.neck(T_c, T_base) is solved, warm-started from the last solution.

T_base is the base pose at the headset pose's arrival (BaseHistory), so the base and head
poses paired in T_neck = T_base^-1 T_target are of the same moment.
"""

from __future__ import annotations

import threading
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from modpack.bridge.safety import stopping_point
from modpack.modules.head.headset import HeadPose
from modpack.modules.head.mapping import HeadMapping, base_pose, se3
from modpack.modules.head.neck_solvers import NeckSolution, NeckSolver
from modpack.runtime.stats import p50_p99_max_ms


@dataclass
class HeadCommand:
    q: np.ndarray  # rad, neck joint command
    solution: NeckSolution  # what q reaches (errors 0 and clamped False for a hold)
    target: pin.SE3  # requested camera pose in the base frame (the reached one for a hold)
    holding: bool
    engaged_now: bool  # this tick (re-)referenced the mapping
    pose_age: float  # s, age of the pose used; -1 when none


def planar(values) -> np.ndarray | None:
    """A base pose (x, y, yaw) or velocity as three finite floats; None if it is not one."""
    try:
        v = np.asarray(values, float)
    except (TypeError, ValueError):
        return None
    return v.copy() if v.shape == (3,) and np.all(np.isfinite(v)) else None


def planar_velocity(values) -> np.ndarray:
    """A base state's velocity; zero where it has none, or a malformed one."""
    v = None if values is None else planar(values)
    return np.zeros(3) if v is None else v


class BaseHistory:
    """Recent base states, to ask where the base was at a given local time.

    Samples are timed by their publisher's stamp, moved onto this machine's clock by the
    smallest (arrival - stamp) seen lately: the clock offset plus the least transport delay.
    That works for a bridge on another machine, and a late arrival (a loaded machine) does
    not make its sample look newer than it is. Between samples the pose is interpolated (yaw
    the short way round); past the newest it is extrapolated with the measured velocity (base
    frame) for at most `max_extrapolation` seconds, then held.
    """

    def __init__(self, horizon: float = 1.0, max_extrapolation: float = 0.05):
        self.horizon = horizon
        self.max_extrapolation = max_extrapolation
        self.stamps: deque[float] = deque()
        self.poses: deque[np.ndarray] = deque()
        self.velocities: deque[np.ndarray] = deque()
        self._offsets: deque[float] = deque(maxlen=256)
        self.offset = 0.0  # s, local time minus publisher stamp
        self._lock = threading.Lock()

    def add(self, arrival: float, stamp: float, pose, velocity=None) -> None:
        with self._lock:  # the module adds from the bus's thread while its loop reads (at)
            self._add(arrival, stamp, pose, velocity)

    def _add(self, arrival: float, stamp: float, pose, velocity=None) -> None:
        pose = planar(pose)
        if pose is None:
            return
        velocity = planar_velocity(velocity)
        stamp = arrival if stamp <= 0 else float(stamp)
        self._offsets.append(arrival - stamp)
        self.offset = min(self._offsets)
        if self.stamps and stamp <= self.stamps[-1]:
            return
        self.stamps.append(stamp)
        self.poses.append(pose.copy())
        self.velocities.append(velocity.copy())
        while len(self.stamps) > 2 and self.stamps[0] < stamp - self.horizon:
            self.stamps.popleft()
            self.poses.popleft()
            self.velocities.popleft()

    def __len__(self) -> int:
        return len(self.stamps)

    def at(self, t: float) -> np.ndarray | None:
        """x, y, yaw at local time t."""
        with self._lock:
            return self._at(t)

    def _at(self, t: float) -> np.ndarray | None:
        if not self.stamps:
            return None
        s = t - self.offset
        stamps = self.stamps
        if s >= stamps[-1]:
            dt = min(s - stamps[-1], self.max_extrapolation)
            x, y, yaw = self.poses[-1]
            vx, vy, wz = self.velocities[-1]
            c, si = np.cos(yaw), np.sin(yaw)
            return np.array([x + (c * vx - si * vy) * dt, y + (si * vx + c * vy) * dt, yaw + wz * dt])
        if s <= stamps[0]:
            return self.poses[0].copy()
        i = bisect_left(stamps, s)
        t0, t1 = stamps[i - 1], stamps[i]
        p0, p1 = self.poses[i - 1], self.poses[i]
        a = (s - t0) / (t1 - t0)
        dyaw = (p1[2] - p0[2] + np.pi) % (2 * np.pi) - np.pi
        return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), p0[2] + a * dyaw])

    def se3_at(self, t: float) -> pin.SE3 | None:
        pose = self.at(t)
        return None if pose is None else base_pose(*pose)


class HeadController:
    def __init__(self, solver: NeckSolver, mapping: HeadMapping, timeout: float, max_acceleration: np.ndarray,
                 reengage_after: float = 0.5):
        self.solver = solver
        self.mapping = mapping
        self.timeout = float(timeout)
        self.reengage_after = float(reengage_after)
        self.last_arrival: float | None = None  # s, arrival of the newest pose followed
        self.epoch = 0  # the headset's tracking jumps when the reference was taken (HeadPose.epoch)
        self.max_acceleration = np.asarray(max_acceleration, float)
        self.q_warm: np.ndarray | None = None
        self.hold_q: np.ndarray | None = None
        self.engagements = 0
        self.clamped_ticks = 0
        self.solves = 0
        self.solve_seconds: deque[float] = deque(maxlen=2048)
        self.last: HeadCommand | None = None

    def rereference(self) -> None:
        """The base's odometry jumped (a simulated world's reset, a relocalisation): the world
        target referenced at engage is in the old odometry, and the neck would reach for it
        (after a reset, 0.43 m ahead: the neck stretched 19 cm up into its joint limits, and the
        next episode began there). The next fresh pose engages again at the measured neck."""
        self.mapping.disengage()
        self.hold_q = None
        self.q_warm = None
        self.last_arrival = None

    def fresh(self, pose: HeadPose | None, now: float) -> bool:
        return pose is not None and now - pose.arrival <= self.timeout

    def step(self, now: float, pose: HeadPose | None, T_base: pin.SE3, q_measured: np.ndarray,
             dq_measured: np.ndarray | None = None) -> HeadCommand:
        q_measured = np.asarray(q_measured, float)
        if not self.fresh(pose, now):
            return self._hold(q_measured, dq_measured, pose, now)
        T_c = se3(pose.matrix)
        engaged_now = False
        if pose.epoch != self.epoch:  # the head's tracking jumped, or a new stream: reference afresh
            self.epoch = pose.epoch
            self.mapping.disengage()
            self.last_arrival = None
            self._latch_stop(q_measured, dq_measured)  # where the neck can stop: no step back
        if (self.mapping.engaged and self.hold_q is not None and self.last_arrival is not None
                and pose.arrival - self.last_arrival > self.reengage_after):
            self.mapping.disengage()  # out of a long gap (the headset off, a reconnect): reference afresh
        if not self.mapping.engaged:
            # out of a hold, reference where the neck is coming to rest (it may still be braking
            # towards hold_q): referencing the measured joints would step the command back
            q_ref = q_measured if self.hold_q is None else self.hold_q
            self.mapping.engage(T_c, T_base, self.solver.camera_pose(q_ref))
            self.q_warm = q_ref.copy()
            self.hold_q = None
            self.engagements += 1
            engaged_now = True
        T_neck = self.mapping.neck(T_c, T_base)
        solution = self.solver.solve(T_neck, self.q_warm)
        self.solves += 1
        self.solve_seconds.append(solution.seconds)
        if not np.all(np.isfinite(solution.q)):  # never send it; hold, and reference afresh
            self.mapping.disengage()
            return self._hold(q_measured, dq_measured, pose, now)
        self.q_warm = solution.q.copy()
        self.hold_q = None
        self.last_arrival = pose.arrival
        if solution.clamped:
            self.clamped_ticks += 1
        self.last = HeadCommand(solution.q.copy(), solution, T_neck, False, engaged_now, now - pose.arrival)
        return self.last

    def _latch_stop(self, q_measured, dq_measured) -> None:
        """hold_q: where the neck can stop (measured position plus its braking distance), once."""
        if self.hold_q is None:
            dq = np.zeros_like(q_measured) if dq_measured is None else np.asarray(dq_measured, float)
            g = self.solver
            self.hold_q = np.clip(stopping_point(q_measured, dq, self.max_acceleration), g.lower, g.upper)

    def _hold(self, q_measured, dq_measured, pose, now) -> HeadCommand:
        self._latch_stop(q_measured, dq_measured)
        solution = self.solver.at(self.hold_q)
        age = -1.0 if pose is None else now - pose.arrival
        self.last = HeadCommand(self.hold_q.copy(), solution, solution.achieved, True, False, age)
        return self.last

    def solve_ms(self) -> tuple[float, float, float] | None:
        """p50, p99, max solve time (ms) over the kept window."""
        return p50_p99_max_ms(tuple(self.solve_seconds))
