"""From a policy's actions to the robot's commands, and back out of a chunk's rows.

`CommandLayout` says what one row of an `ActionChunk` holds: each commanded joint group's
positions (rad), each gripper's opening (m) and the base's absolute target (x m, y m, yaw
rad), in the order the robot's action layout (`robot.action`) first names them. The player
splits rows with it; the policy process fills them with `ActionDecoder`:

- a joint group's segment is its positions as they are (what cmd/<group> recorded);
- a gripper segment is its opening;
- the base segment is relative to the base pose the observation saw (training made it so,
  `interpolate.relative_se2`), so it becomes absolute with `interpolate.absolute_se2` from
  that same pose: the measured one, or with `policy.base_anchor=command` the target last
  commanded (`samples.observe` picks it either way);
- a head-pose segment (arx5: the camera pose, xyz_rot6d) goes through the head module's neck
  solver, warm-started along the chunk, to the neck group's joint positions.

Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from modpack.datasets import interpolate
from modpack.modules.head.mapping import pose_from_xyz_rot6d

HEAD_POSE = "head_pose"


class DeployError(ValueError):
    """A checkpoint or config deploy cannot run (str(): the one line for the user)."""


@dataclass(frozen=True)
class Slot:
    kind: str  # joints | gripper | base
    name: str  # group name ("base" for the base)
    at: slice  # columns of a command row


class CommandLayout:
    def __init__(self, robot_cfg):
        groups = dict(robot_cfg.groups)
        slots: list[Slot] = []
        at = 0

        def add(kind: str, name: str, dim: int) -> None:
            nonlocal at
            if any(s.kind == kind and s.name == name for s in slots):
                raise DeployError(f"robot.action commands {kind} of {name} twice")
            slots.append(Slot(kind, name, slice(at, at + dim)))
            at += dim

        for seg in robot_cfg.action:
            src = str(seg.source)
            if src == "base":
                add("base", "base", 3)
            elif src == HEAD_POSE:
                head = robot_cfg.head_group
                if head is None or head not in groups:
                    raise DeployError(f"robot {robot_cfg.name}: a head_pose action needs robot.head_group")
                add("joints", str(head), len(groups[head].joints))
            elif src.endswith(".gripper"):
                add("gripper", src[: -len(".gripper")], 1)
            else:
                if src not in groups:
                    raise DeployError(f"robot.action segment {seg.name}: no joint group named {src}")
                add("joints", src, len(groups[src].joints))
        jointed = {s.name for s in slots if s.kind == "joints"}
        lone = [s.name for s in slots if s.kind == "gripper" and s.name not in jointed]
        if lone:
            raise DeployError(f"robot.action commands the gripper of {lone[0]} but not its joints: "
                              "a joint command carries both")
        self.slots = slots
        self.dim = at

    @property
    def groups(self) -> list[str]:
        return [s.name for s in self.slots if s.kind == "joints"]

    @property
    def has_base(self) -> bool:
        return any(s.kind == "base" for s in self.slots)

    def slot(self, kind: str, name: str) -> Optional[Slot]:
        return next((s for s in self.slots if s.kind == kind and s.name == name), None)

    def split(self, row: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], Optional[np.ndarray]]:
        """(joint positions by group, gripper openings by group (1 value), base target or None)."""
        joints, grippers, base = {}, {}, None
        for s in self.slots:
            value = np.asarray(row[s.at], float)
            if s.kind == "joints":
                joints[s.name] = value
            elif s.kind == "gripper":
                grippers[s.name] = value
            else:
                base = value
        return joints, grippers, base

    def join(self, joints: dict, grippers: dict, base: Optional[np.ndarray]) -> np.ndarray:
        row = np.zeros(self.dim)
        for s in self.slots:
            row[s.at] = base if s.kind == "base" else (joints if s.kind == "joints" else grippers)[s.name]
        return row


class ActionDecoder:
    """A chunk of policy actions (K x action_dim, robot units) -> K command rows."""

    def __init__(self, cfg, model):
        self.robot = cfg.robot
        self.model = model
        self.layout = CommandLayout(cfg.robot)
        self.segments = []  # (segment config, columns of an action)
        at = 0
        for seg in cfg.robot.action:
            self.segments.append((seg, slice(at, at + int(seg.dim))))
            at += int(seg.dim)
        self.action_dim = at
        self.neck = None
        if any(str(seg.source) == HEAD_POSE for seg, _ in self.segments):
            from modpack.modules.head.neck_solvers import SOLVERS

            head_seg = next(seg for seg, _ in self.segments if str(seg.source) == HEAD_POSE)
            solver = SOLVERS.get(str(head_seg.representation))
            if solver is None:
                raise DeployError(f"no neck solver for a {head_seg.representation} head action "
                                  f"(available: {', '.join(sorted(SOLVERS))})")
            head_cfg = (cfg.modules or {}).get("head") or {}
            self.neck = solver(model, str(cfg.robot.head_group), head_cfg)

    def commands(self, actions: np.ndarray, base_pose: np.ndarray, measured: dict[str, np.ndarray]) -> np.ndarray:
        """`base_pose`: the base pose (x, y, yaw) the observation saw (its base action's
        reference); `measured`: each group's
        measured positions (the neck solver's other joints and its warm start)."""
        actions = np.asarray(actions, float)
        if actions.ndim != 2 or actions.shape[1] != self.action_dim:
            raise DeployError(f"the policy gave actions of shape {actions.shape}, robot.action needs K x {self.action_dim}")
        rows = np.zeros((len(actions), self.layout.dim))
        for seg, cols in self.segments:
            src, values = str(seg.source), actions[:, cols]
            if src == "base":
                rows[:, self.layout.slot("base", "base").at] = interpolate.absolute_se2(values, base_pose)
            elif src == HEAD_POSE:
                for name, q in measured.items():
                    self.model.set_positions(name, q)
                head = str(self.robot.head_group)
                q = np.asarray(measured.get(head, self.model.groups[head].home), float)
                slot = self.layout.slot("joints", head).at
                for k, v in enumerate(values):
                    q = self.neck.solve(pose_from_xyz_rot6d(v), q).q
                    rows[k, slot] = q
            elif src.endswith(".gripper"):
                rows[:, self.layout.slot("gripper", src[: -len(".gripper")]).at] = values
            else:
                rows[:, self.layout.slot("joints", src).at] = values
        return rows
