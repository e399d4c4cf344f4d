"""The leader arm's body: forward dynamics of leader.urdf (pinocchio) under motor torques,
joint friction, hard joint stops and an operator's hand.

One step is semi-implicit Euler with the dissipative and spring terms taken implicitly, so
the light distal links stay stable at a 1 ms step:

    (M + dt (B + J^T D J) + dt^2 J^T K J) v+ = M v + dt (tau_motor - h(q, v) + J^T F_spring)

with M the mass matrix plus the servos' reflected rotor inertia (armature), h = C(q, v) v + g,
B the viscous friction, and the hand a 6-D spring-damper (K, D) from the tip frame to a
target pose. Coulomb friction (with stiction) is then applied as bounded joint impulses by
projected Gauss-Seidel on the same system, so a joint whose net torque stays below its
friction does not creep.

Joint stops are unilateral velocity constraints on the same system, solved before friction:
a joint on its stop (or one that would pass it within the step) is locked there while the
impulse that holds it pushes it into the stop, and the free joints move under the reduced
dynamics (the locked joints' rows and columns taken out of the system). A stop is thus not a
clip: the torque that a stop takes up does not reach the neighbouring joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import pinocchio as pin

#: Estimated joint friction and reflected rotor inertia per catalog model, backdriven through
#: the gearbox. ROBOTIS publishes neither; Coulomb friction is taken as the order of the torque
#: constant x no-load current (N m), viscous friction N m s/rad, armature kg m^2.
SERVO_FRICTION = {
    "XL330-M288-T": (0.05, 0.004, 2.0e-5),
    "XC330-T288-T": (0.06, 0.005, 2.5e-5),
    "XL430-W250-T": (0.12, 0.01, 6.0e-5),
    "XM430-W210-T": (0.15, 0.012, 8.0e-5),
    "XM430-W350-T": (0.20, 0.015, 1.0e-4),
    "XM540-W270-T": (0.40, 0.03, 2.5e-4),
}
DEFAULT_FRICTION = (0.1, 0.01, 5.0e-5)


def _same(a: Optional[np.ndarray], b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return np.array_equal(a, b)


@dataclass
class HandSpring:
    """The operator's hand on the tip: a stiff spring-damper to a target pose (world frame)."""

    stiffness: float = 400.0  # N/m
    damping: float = 8.0  # N s/m
    rot_stiffness: float = 10.0  # N m/rad
    rot_damping: float = 0.1  # N m s/rad
    target: Optional[pin.SE3] = None  # None: no hand on the arm
    # A person holds the arm's posture too, not only its tip: a 7-joint arm held by the tip
    # alone sags along its redundant direction (the elbow swings, the passive wrist joints
    # follow) until the engage check refuses it. A weak spring per joint to the hand's joint
    # target, on while the hand holds the tip (stiffness > 0).
    posture_stiffness: float = 2.0  # N m/rad
    posture_damping: float = 0.05  # N m s/rad
    posture: Optional[np.ndarray] = None  # rad, the joint target the hand's tip pose comes from


@dataclass
class ArmBody:
    model: pin.Model
    data: pin.Data
    tip: int  # frame id of the tip (end effector)
    coulomb: np.ndarray
    viscous: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    q: np.ndarray
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hand: HandSpring = field(default_factory=HandSpring)
    t: float = 0.0

    @classmethod
    def from_urdf(cls, urdf: Path, servos: list[str], q0=None, lower=None, upper=None,
                  friction_scale: float = 1.0) -> "ArmBody":
        model = pin.buildModelFromUrdf(str(urdf))
        if len(servos) != model.nv:
            raise ValueError(f"{urdf}: {model.nv} joints but {len(servos)} servos")
        figures = np.array([SERVO_FRICTION.get(s, DEFAULT_FRICTION) for s in servos])
        model.armature = figures[:, 2].copy()
        lo = model.lowerPositionLimit.copy() if lower is None else np.asarray(lower, float)
        hi = model.upperPositionLimit.copy() if upper is None else np.asarray(upper, float)
        q = np.clip(np.zeros(model.nq) if q0 is None else np.asarray(q0, float), lo, hi)
        tip = model.nframes - 1
        return cls(model=model, data=model.createData(), tip=tip, coulomb=figures[:, 0] * friction_scale,
                   viscous=figures[:, 1] * friction_scale, lower=lo, upper=hi, q=q, v=np.zeros(model.nv))

    def tip_pose(self, q: Optional[np.ndarray] = None) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, self.q if q is None else q)
        return self.data.oMf[self.tip].copy()

    def gravity(self, q: Optional[np.ndarray] = None) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, self.q if q is None else q).copy()

    def __post_init__(self) -> None:
        n = self.model.nv
        self._lower_tri = np.tril_indices(n, -1)  # where crba leaves M unfilled (it fills the upper triangle)
        self._diag = np.diag_indices(n)
        self.locked = np.zeros(n, dtype=np.int8)  # -1: held on its lower stop, +1: on its upper, 0: free
        self._rest: Optional[tuple] = None  # (q, tau, damping, hand target) of a step that changed nothing

    @staticmethod
    def _stop_solve(A: np.ndarray, rhs: np.ndarray, v_lo: np.ndarray, v_hi: np.ndarray,
                    side: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Velocities v with A v = rhs + lam, v_lo <= v <= v_hi, and the stop impulses lam
        pushing only out of a stop (lam_i >= 0 on a lower one, <= 0 on an upper one, 0 on a free
        joint): an active set over the locked joints, warm-started from `side` (updated in
        place). Returns v, the free joints (None: all of them) and the inverse of their block of
        A (the reduced system's, which friction then works on)."""
        n = len(rhs)
        if not side.any():  # nothing held: the unconstrained step, if it passes no stop (most steps)
            W = np.linalg.inv(A)
            v = W @ rhs
            if (v >= v_lo).all() and (v <= v_hi).all():
                return v, None, W
        for _ in range(2 * n + 2):
            held = np.flatnonzero(side)
            if not len(held):
                free = np.arange(n)
                W = np.linalg.inv(A)
                v = W @ rhs
            else:
                free = np.flatnonzero(side == 0)
                v = np.where(side < 0, v_lo, v_hi)
                A_f = A[free]
                W = np.linalg.inv(A_f[:, free])
                v[free] = W @ (rhs[free] - A_f[:, held] @ v[held])
            over = np.maximum(v - v_hi, v_lo - v)
            over[held] = 0.0
            k = int(np.argmax(over))
            if over[k] > 1e-12:  # a free joint would pass its stop: it stops there
                side[k] = 1 if v[k] > v_hi[k] else -1
                continue
            if len(held):
                wrong = (A[held] @ v - rhs[held]) * side[held]  # the stops' impulses; > 0: one pulls its joint in
                k = int(np.argmax(wrong))
                if wrong[k] > 1e-12:  # so it lets go
                    side[held[k]] = 0
                    continue
            break
        return v, free, W

    @staticmethod
    def _friction_impulse(W: np.ndarray, v_free: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Joint impulses |lam_i| <= bound_i that stop as many joints as friction can hold:
        an active set over "stuck" joints (v_i = 0 with |lam_i| inside its bound), the others
        sliding with lam_i at the bound, opposing the motion. W is the inverse of the system
        matrix: a joint impulse lam changes the velocities by W lam. Returns lam and the joints
        it stops (their velocity is then 0 up to rounding: the caller makes it exactly 0)."""
        n = len(v_free)
        lam = np.zeros(n)
        has = bound > 0
        if not has.any():
            return lam, has
        # warm start: a joint that friction alone cannot stop (diagonal estimate) slides
        sliding = has & (np.abs(v_free) > W.diagonal() * bound)
        lam[sliding] = -np.sign(v_free[sliding]) * bound[sliding]
        stuck = has & ~sliding
        for _ in range(n + 1):
            s = np.flatnonzero(stuck)
            if not len(s):
                break
            rest = v_free[s] + W[s] @ lam  # lam is zero on the stuck joints
            lam_s = np.linalg.solve(W[np.ix_(s, s)], -rest)
            over = np.abs(lam_s) / bound[s]
            k = int(np.argmax(over))  # the joint friction can hold least well slides first
            if over[k] <= 1.0 + 1e-12:
                lam[s] = lam_s
                break
            worst = s[k]
            lam[worst] = np.sign(lam_s[k]) * bound[worst]
            stuck[worst] = False
        return lam, stuck

    def step(self, tau_motor: np.ndarray, dt: float, motor_damping: Optional[np.ndarray] = None) -> None:
        """One step under the motors' torques; `motor_damping` (N m s/rad per joint, taken
        implicitly like the friction's viscous part) is the part of the motors' torque that goes
        as -c v: a position loop's D term and the back-EMF of a voltage-driven (PWM) servo.

        An arm at rest under the same inputs as the step that left it there stays there (the
        step is a function of q, v, the inputs and the stops held): that step is not computed
        again, which is what an emulated arm resting on its stops or held by friction costs."""
        model, data, q, v = self.model, self.data, self.q, self.v
        tau_motor = np.asarray(tau_motor, float)
        rest = self._rest
        if (rest is not None and rest[3] is self.hand.target and np.array_equal(rest[0], q)
                and np.array_equal(rest[1], tau_motor) and _same(rest[2], motor_damping) and not v.any()):
            self.t += dt
            return
        q0, locked0 = q, self.locked.copy()
        A = pin.crba(model, data, q).copy()
        A[self._lower_tri] = A.T[self._lower_tri]  # M, symmetric
        h = pin.nonLinearEffects(model, data, q, v)
        rhs = A @ v + dt * (tau_motor - h)
        A[self._diag] += dt * (self.viscous if motor_damping is None else self.viscous + motor_damping)
        hand = self.hand
        if hand.target is not None:
            pin.framesForwardKinematics(model, data, q)
            J = pin.computeFrameJacobian(model, data, q, self.tip, pin.LOCAL_WORLD_ALIGNED)
            pose = data.oMf[self.tip]
            err_p = hand.target.translation - pose.translation
            err_r = pose.rotation @ pin.log3(pose.rotation.T @ hand.target.rotation)
            K = np.array([hand.stiffness] * 3 + [hand.rot_stiffness] * 3)
            D = np.array([hand.damping] * 3 + [hand.rot_damping] * 3)
            A += J.T @ ((dt * D + dt * dt * K)[:, None] * J)
            rhs += dt * J.T @ (K * np.concatenate([err_p, err_r]))
            if hand.posture is not None and hand.stiffness > 0 and hand.posture_stiffness > 0:
                A[self._diag] += dt * hand.posture_damping + dt * dt * hand.posture_stiffness
                rhs += dt * hand.posture_stiffness * (hand.posture - q)
        # stops first (unilateral constraints on the velocity after the step), then friction on
        # the free joints' reduced system
        side = self.locked
        if side.any():
            side[(side < 0) & (q > self.lower + 1e-9)] = 0  # a joint moved off its stop elsewhere (set_pose)
            side[(side > 0) & (q < self.upper - 1e-9)] = 0
        v_new, free, W = self._stop_solve(A, rhs, (self.lower - q) / dt, (self.upper - q) / dt, side)
        if free is None or len(free) == len(side):
            lam, stuck = self._friction_impulse(W, v_new, dt * self.coulomb)
            v_new = v_new + W @ lam
            v_new[stuck] = 0.0
        elif len(free):
            v_f = v_new[free]
            lam, stuck = self._friction_impulse(W, v_f, dt * self.coulomb[free])
            v_f = v_f + W @ lam
            v_f[stuck] = 0.0
            v_new[free] = v_f
        q_new = q + dt * v_new
        # the stops hold above; this only catches rounding (inelastic)
        low, high = q_new < self.lower, q_new > self.upper
        v_new[low & (v_new < 0)] = 0.0
        v_new[high & (v_new > 0)] = 0.0
        self.q = np.clip(q_new, self.lower, self.upper)
        self.v = v_new
        self.t += dt
        # a fixed point: from rest, to the same rest (a step that only stops the arm is none)
        at_rest = not v.any() and not v_new.any() and np.array_equal(self.q, q0) and np.array_equal(self.locked, locked0)
        self._rest = (self.q.copy(), tau_motor.copy(), None if motor_damping is None else np.array(motor_damping, float),
                      self.hand.target) if at_rest and (self.hand.posture is None or self.hand.target is None) else None
