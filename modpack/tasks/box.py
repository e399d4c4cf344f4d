"""Box transfer with haptic feedback (paper section 4.2, robot rby1m).

A box stands on a cabinet in front of the robot; beside it stands a rack with a high and a
low shelf, one of them already holding a box. The robot lifts the box with both arms and
places it on the free shelf. Success: the box rests, upright and released, on that shelf.
The wrist F/T sensors see the squeeze and the box's weight: what haptics and the
[All Cam + Torque] policy feel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import mujoco
import numpy as np

from modpack.sim.physics.robot_spec import WORLD_CONAFFINITY, WORLD_CONTYPE
from modpack.tasks.base import SimTask, pose7, scenario
from modpack.tasks.props import static_box

BOX_RGBA = [0.7, 0.5, 0.3, 1.0]


@dataclass
class BoxParams:
    cabinet_x: float = 0.85  # m, cabinet centre ahead of the robot's start; [0.4, 3]
    cabinet_half: List[float] = field(default_factory=lambda: [0.25, 0.4, 0.4])  # m, half sizes (x, y, z: top at 2 z); each in (0, 2]
    box_half: List[float] = field(default_factory=lambda: [0.1, 0.14, 0.09])  # m, box half sizes (x deep, y wide, z tall); each in (0.02, 0.5]
    box_mass: float = 1.0  # kg; (0, 20]
    box_x: List[float] = field(default_factory=lambda: [-0.08, -0.02])  # m, range of the box's start x relative to the cabinet centre; ordered pair
    box_y: List[float] = field(default_factory=lambda: [-0.05, 0.05])  # m, range of its start y; ordered pair
    rack_pos: List[float] = field(default_factory=lambda: [0.3, -1.1])  # m, rack centre (x, y); the robot turns right to face it; any values
    shelf_heights: List[float] = field(default_factory=lambda: [0.55, 1.0])  # m, top surface of the low and the high shelf; each in (0.05, 2]
    shelf_half: List[float] = field(default_factory=lambda: [0.25, 0.2])  # m, shelf board half sizes (along the rack's face, depth); each in (0.05, 1]
    robot_start_jitter: List[float] = field(default_factory=lambda: [0.03, 0.03, 0.05])  # m, m, rad: uniform jitter of the base's start pose; each in [0, 0.5]


class BoxTask(SimTask):
    name = "box"
    Params = BoxParams
    # Paper, appendix table "Demonstration and evaluation rollout splits across target shelf configurations".
    demo_split = {scenario(shelf="high"): 54, scenario(shelf="low"): 48}
    rollout_split = {scenario(shelf="high"): 10, scenario(shelf="low"): 10}

    def build(self, spec, scene) -> None:
        p = self.params
        hx, hy, hz = p.cabinet_half
        cabinet = spec.worldbody.add_body(name="cabinet", pos=[p.cabinet_x, 0, 0])
        static_box(cabinet, "cabinet", (0, 0, hz), (hx, hy, hz), (0.45, 0.47, 0.5, 1))
        rack = spec.worldbody.add_body(name="rack", pos=[p.rack_pos[0], p.rack_pos[1], 0])
        sx, sy = p.shelf_half
        for level, top in zip(("low", "high"), p.shelf_heights):
            static_box(rack, f"shelf_{level}", (0, 0, top - 0.015), (sx, sy, 0.015), (0.35, 0.25, 0.18, 1))
        for cx in (-sx, sx):
            for cy in (-sy, sy):
                static_box(rack, "", (cx, cy, max(p.shelf_heights) / 2), (0.015, 0.015, max(p.shelf_heights) / 2),
                           (0.3, 0.3, 0.3, 1))
        geom = dict(contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, friction=[1.0, 0.01, 0.001], condim=4)
        for name in ("box", "placed_box"):
            body = spec.worldbody.add_body(name=name, pos=[p.cabinet_x, 0, 2 * hz + p.box_half[2]])
            body.add_freejoint(name=name)
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(p.box_half), mass=p.box_mass,
                          rgba=BOX_RGBA, **geom)

    def bind(self, scene) -> None:
        m = scene.m
        self.box_body = m.body("box").id
        self.box_qpos = m.joint("box").qposadr[0]
        self.box_dof = m.joint("box").dofadr[0]
        self.box_geom = m.geom("box").id
        self.placed_qpos = m.joint("placed_box").qposadr[0]
        self.robot_bodies = {m.body(n).id for n in scene.layout.robot_bodies}

    def _shelf_top(self, level: str) -> float:
        return float(self.params.shelf_heights[0 if level == "low" else 1])

    def place(self, scene, rng, which) -> None:
        p, d = self.params, scene.d
        top = 2 * p.cabinet_half[2] + p.box_half[2] + 0.001
        x, y = p.cabinet_x + rng.uniform(*p.box_x), rng.uniform(*p.box_y)
        d.qpos[self.box_qpos:self.box_qpos + 7] = [x, y, top, 1, 0, 0, 0]
        occupied = "low" if which["shelf"] == "high" else "high"
        z = self._shelf_top(occupied) + p.box_half[2] + 0.001
        d.qpos[self.placed_qpos:self.placed_qpos + 7] = [p.rack_pos[0], p.rack_pos[1], z, 1, 0, 0, 0]
        if scene.robot_cfg.base is not None:
            start = np.asarray(scene.robot_cfg.base.home, float) + rng.uniform(-1, 1, 3) * np.asarray(p.robot_start_jitter)
            d.qpos[scene.base_qpos] = start
            d.ctrl[scene.base_actuators] = start

    def _touching_robot(self, scene) -> bool:
        m, d = scene.m, scene.d
        for c in d.contact[:d.ncon]:
            if self.box_geom in (c.geom1, c.geom2):
                other = c.geom2 if c.geom1 == self.box_geom else c.geom1
                if m.geom_bodyid[other] in self.robot_bodies:
                    return True
        return False

    def success(self, scene) -> bool:
        """On the commanded shelf's footprint, its bottom on the board, upright, still and released."""
        d, p = scene.d, self.params
        pos = d.xpos[self.box_body]
        rel = pos[:2] - np.asarray(p.rack_pos)
        on_board = abs(rel[0]) < p.shelf_half[0] and abs(rel[1]) < p.shelf_half[1]
        bottom = pos[2] - p.box_half[2]
        level = self.current["shelf"] if self.current else "high"
        at_height = abs(bottom - self._shelf_top(level)) < 0.02
        upright = d.xmat[self.box_body].reshape(3, 3)[2, 2] > np.cos(np.radians(15))
        still = np.linalg.norm(d.qvel[self.box_dof:self.box_dof + 6]) < 0.05
        return bool(on_board and at_height and upright and still and not self._touching_robot(scene))

    def objects(self, scene) -> dict[str, list[float]]:
        d, m = scene.d, scene.m
        placed = m.body("placed_box").id
        p = self.params
        level = self.current["shelf"] if self.current else "high"
        return {"box": pose7(d.xpos[self.box_body], d.xmat[self.box_body]),
                "placed_box": pose7(d.xpos[placed], d.xmat[placed]),
                "target_shelf": [p.rack_pos[0], p.rack_pos[1], self._shelf_top(level), 1.0, 0.0, 0.0, 0.0]}
