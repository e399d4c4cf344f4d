"""Furniture the tasks share: static boxes (counters, cabinets, shelves) and an open container."""

from __future__ import annotations

import mujoco

from modpack.sim.physics.robot_spec import WORLD_CONAFFINITY, WORLD_CONTYPE


def static_box(parent, name: str, center, half, rgba, friction=(1.0, 0.005, 0.0001)) -> None:
    parent.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(center), size=list(half), rgba=list(rgba),
                    contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, friction=list(friction))


def open_box(parent, name: str, inner_half_x: float, inner_half_y: float, height: float, wall: float, rgba) -> None:
    """A container open at the top: a floor and four walls, the body's origin at its floor's centre."""
    static_box(parent, f"{name}/floor", (0, 0, wall / 2), (inner_half_x + wall, inner_half_y + wall, wall / 2), rgba)
    hx, hy, hz = inner_half_x + wall / 2, inner_half_y + wall / 2, height / 2
    for side, (cx, cy, sx, sy) in {"+x": (hx, 0, wall / 2, hy + wall / 2), "-x": (-hx, 0, wall / 2, hy + wall / 2),
                                   "+y": (0, hy, hx, wall / 2), "-y": (0, -hy, hx, wall / 2)}.items():
        static_box(parent, f"{name}/wall{side}", (cx, cy, hz), (sx, sy, hz), rgba)
