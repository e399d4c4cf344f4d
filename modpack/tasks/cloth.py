"""Cloth placement with active perception (paper section 4.1, robot arx5).

A cloth lies on a counter in front of the robot; a basket stands on the floor to the
robot's left or right, outside the head camera's starting view. Success: the cloth rests
inside the basket.

The cloth is a soft proxy, not MuJoCo flex: a 9x9 flex grid alone steps at about 680 Hz on
this machine and a 6x6 one at 1.9 kHz (`modpack bench sim` measures both), against the
500 Hz the bridge needs beside the robot on two cores, and a parallel gripper cannot pinch
a flex sheet lying flat. The proxy is a bunched towel: a thick centre fold the gripper
closes on, with two flaps on compliant hinges that sag when it is lifted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import mujoco
import numpy as np

from modpack.sim.physics.robot_spec import WORLD_CONAFFINITY, WORLD_CONTYPE
from modpack.tasks.base import SimTask, pose7, scenario
from modpack.tasks.props import open_box, static_box

COLOURS = {"pink": [0.95, 0.45, 0.65, 1.0], "blue": [0.2, 0.35, 0.85, 1.0]}


@dataclass
class ClothParams:
    counter_x: float = 1.05  # m, counter centre ahead of the robot's start; [0.5, 3]
    counter_half: List[float] = field(default_factory=lambda: [0.3, 0.6, 0.36])  # m, counter half sizes (x, y, z: top at 2 z); each in (0, 2]
    cloth_x: List[float] = field(default_factory=lambda: [0.82, 0.92])  # m, range of the cloth's start x (on the counter); ordered pair
    cloth_y: List[float] = field(default_factory=lambda: [-0.3, -0.12])  # m, range of its start y (in front of the right arm); ordered pair
    cloth_yaw: List[float] = field(default_factory=lambda: [-0.4, 0.4])  # rad, range of its start yaw; ordered pair
    cloth_mass: float = 0.12  # kg, whole cloth; (0, 2]
    basket_x: float = -0.1  # m, basket centre x; [-3, 3]
    basket_y: float = 1.15  # m, basket centre distance to the side (left: +, right: -); [0.5, 5]
    basket_inner: List[float] = field(default_factory=lambda: [0.22, 0.22])  # m, half inner size (x, y); each in (0.05, 1]
    basket_height: float = 0.2  # m, wall height; (0.02, 1]
    robot_start_jitter: List[float] = field(default_factory=lambda: [0.03, 0.03, 0.05])  # m, m, rad: uniform jitter of the base's start pose; each in [0, 0.5]


class ClothTask(SimTask):
    name = "cloth"
    Params = ClothParams
    expert = "modpack.tasks.cloth_expert:ClothExpert"
    # Paper, appendix table "Demonstration and rollout splits across task configurations".
    demo_split = {scenario(cloth="pink", basket="left"): 33, scenario(cloth="blue", basket="left"): 31,
                  scenario(cloth="pink", basket="right"): 28, scenario(cloth="blue", basket="right"): 33}
    rollout_split = {scenario(cloth="pink", basket="left"): 6, scenario(cloth="blue", basket="left"): 6,
                     scenario(cloth="pink", basket="right"): 6, scenario(cloth="blue", basket="right"): 7}

    FOLD = (0.035, 0.05, 0.018)  # m, half sizes of the centre fold (x, y, z)
    FLAP = (0.035, 0.05, 0.006)  # m, half sizes of each flap

    def build(self, spec, scene) -> None:
        p = self.params
        hx, hy, hz = p.counter_half
        counter = spec.worldbody.add_body(name="counter", pos=[p.counter_x, 0, 0])
        static_box(counter, "counter", (0, 0, hz), (hx, hy, hz), (0.75, 0.68, 0.55, 1))
        basket = spec.worldbody.add_body(name="basket", mocap=True, pos=[p.basket_x, p.basket_y, 0])
        open_box(basket, "basket", p.basket_inner[0], p.basket_inner[1], p.basket_height, 0.015, (0.55, 0.35, 0.15, 1))
        cloth = spec.worldbody.add_body(name="cloth", pos=[0.85, -0.2, 2 * hz + self.FOLD[2]])
        cloth.add_freejoint(name="cloth")
        fold_mass = p.cloth_mass * 0.6
        flap_mass = p.cloth_mass * 0.2
        geom = dict(contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, friction=[1.2, 0.02, 0.002], condim=4,
                    solref=[0.01, 1.0], solimp=[0.8, 0.95, 0.003, 0.5, 2])  # soft contacts: a cloth gives
        cloth.add_geom(name="cloth/fold", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(self.FOLD), mass=fold_mass,
                       rgba=COLOURS["pink"], **geom)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            flap = cloth.add_body(name=f"cloth/flap_{side}", pos=[0, sign * self.FOLD[1], -self.FOLD[2] + self.FLAP[2]])
            j = flap.add_joint(name=f"cloth/hinge_{side}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[sign, 0, 0])
            j.range = [-1.6, 0.3]
            j.limited = True
            j.stiffness = [0.02, 0, 0]  # N m/rad: a limp flap that sags under its own weight
            j.armature = 1e-5
            flap.add_geom(name=f"cloth/flap_{side}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          pos=[0, sign * self.FLAP[1], 0], size=list(self.FLAP), mass=flap_mass,
                          rgba=COLOURS["pink"], **geom)

    def bind(self, scene) -> None:
        m = scene.m
        self.cloth_body = m.body("cloth").id
        self.cloth_qpos = m.joint("cloth").qposadr[0]
        self.cloth_dof = m.joint("cloth").dofadr[0]
        self.cloth_geoms = [m.geom(n).id for n in ("cloth/fold", "cloth/flap_left", "cloth/flap_right")]
        self.basket_mocap = m.body("basket").mocapid[0]
        self.hinge_qpos = [m.joint(f"cloth/hinge_{s}").qposadr[0] for s in ("left", "right")]

    def place(self, scene, rng, which) -> None:
        p, m, d = self.params, scene.m, scene.d
        for g in self.cloth_geoms:
            m.geom_rgba[g] = COLOURS[which["cloth"]]
        side = 1.0 if which["basket"] == "left" else -1.0
        d.mocap_pos[self.basket_mocap] = [p.basket_x, side * p.basket_y, 0.0]
        x, y, yaw = rng.uniform(*p.cloth_x), rng.uniform(*p.cloth_y), rng.uniform(*p.cloth_yaw)
        z = 2 * p.counter_half[2] + self.FOLD[2] + 0.001
        d.qpos[self.cloth_qpos:self.cloth_qpos + 7] = [x, y, z, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        for a in self.hinge_qpos:
            d.qpos[a] = 0.0
        if scene.robot_cfg.base is not None:
            jitter = rng.uniform(-1, 1, 3) * np.asarray(p.robot_start_jitter)
            start = np.asarray(scene.robot_cfg.base.home, float) + jitter
            d.qpos[scene.base_qpos] = start
            d.ctrl[scene.base_actuators] = start

    def _basket_centre(self, scene) -> np.ndarray:
        return scene.d.mocap_pos[self.basket_mocap].copy()

    def success(self, scene) -> bool:
        """The cloth's centre fold is inside the basket's walls, below their top, and at rest."""
        d, p = scene.d, self.params
        pos = d.xpos[self.cloth_body]
        rel = pos - self._basket_centre(scene)
        inside = abs(rel[0]) < p.basket_inner[0] and abs(rel[1]) < p.basket_inner[1] and rel[2] < p.basket_height
        resting = np.linalg.norm(d.qvel[self.cloth_dof:self.cloth_dof + 3]) < 0.05
        return bool(inside and resting)

    def objects(self, scene) -> dict[str, list[float]]:
        d = scene.d
        basket = self._basket_centre(scene)
        return {"cloth": pose7(d.xpos[self.cloth_body], d.xmat[self.cloth_body]),
                "basket": [float(v) for v in basket] + [1.0, 0.0, 0.0, 0.0]}
