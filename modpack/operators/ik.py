"""Inverse kinematics of one joint group for the expert operator: the joint positions that put
the group's end-effector frame at a pose in the robot's base frame (pinocchio, damped least
squares inside the joint limits). The leader arm is a kinematic replica of the follower, so
these are also the leader's joints the operator's hand must hold."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from modpack.robots.model import RobotModel

ROTATION_WEIGHT = 0.3  # m per rad: how much one radian of orientation error counts against one metre


class IKError(ValueError):
    """No joint positions reach the pose within tolerance (one line)."""


class GroupIK:
    def __init__(self, model: RobotModel, group: str):
        self.g = model.groups[group]
        self.model = self.g.instance.model
        self.data = self.model.createData()
        self.mount = self.g.instance.mount
        self.q_full = self.g.instance.q.copy()  # the other groups of the same instance stay at home

    def fk(self, q: np.ndarray) -> pin.SE3:
        """End-effector pose in the base frame at group joints q."""
        full = self.q_full.copy()
        full[self.g.q_index] = q
        pin.framesForwardKinematics(self.model, self.data, full)
        return self.mount * self.data.oMf[self.g.ee_frame_id]

    def _error(self, q: np.ndarray, target: pin.SE3) -> np.ndarray:
        here = self.fk(q)
        return np.concatenate([target.translation - here.translation,
                               ROTATION_WEIGHT * (here.rotation @ pin.log3(here.rotation.T @ target.rotation))])

    def solve(self, target: pin.SE3, seed: np.ndarray, iterations: int = 200, tol: float = 2e-3,
              damping: float = 1e-3) -> np.ndarray:
        """Joints reaching `target` (base frame), starting from `seed`; raises IKError when the
        residual stays above `tol` (m, with radians weighted by ROTATION_WEIGHT)."""
        g = self.g
        q = np.clip(np.asarray(seed, float), g.lower, g.upper)
        W = np.diag([1, 1, 1, ROTATION_WEIGHT, ROTATION_WEIGHT, ROTATION_WEIGHT])
        for _ in range(iterations):
            err = self._error(q, target)
            if np.linalg.norm(err) < tol:
                return q
            full = self.q_full.copy()
            full[g.q_index] = q
            J = pin.computeFrameJacobian(self.model, self.data, full, g.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:, g.v_index]
            J = np.vstack([self.mount.rotation @ J[:3], self.mount.rotation @ J[3:]])
            J = W @ J
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
            step = np.linalg.norm(dq)
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, g.lower, g.upper)
        err = np.linalg.norm(self._error(q, target))
        if err < tol:
            return q
        raise IKError(f"{g.name}: no joint positions reach {np.round(target.translation, 3).tolist()} "
                      f"(residual {err * 1e3:.0f} mm)")
