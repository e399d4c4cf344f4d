"""What a simulated task is: objects added to the physics scene, a seeded reset, a success
check, the privileged state an expert plans from, and the paper's scenario splits.

A task is a config (`conf/task/<name>.yaml`, whose `sim:` block is typed by the task's
`Params` dataclass) plus a class registered under the `modpack.tasks` entry point. Tasks
stand on the simulated world (`modpack.sim.physics.scene.SimScene`); the world finds a
task only through the registry.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from modpack.config.ranges import numbers, problem
from modpack.bus.reports import to_json


class TaskConfigError(ValueError):
    """A task's `sim:` settings do not fit its schema (str() is the one line for the user)."""


@dataclass(frozen=True)
class Scenario:
    """One evaluation condition (cloth: colour x basket side; box: target shelf)."""

    values: tuple[tuple[str, str], ...]

    def __getitem__(self, key: str) -> str:
        return dict(self.values)[key]

    @classmethod
    def from_dict(cls, values: dict) -> "Scenario":
        return cls(tuple((str(k), str(v)) for k, v in values.items()))

    @property
    def label(self) -> str:
        """"colour=red, side=left"; "every rollout" for a task without scenarios."""
        return ", ".join(f"{k}={v}" for k, v in self.values) or "every rollout"

    def as_dict(self) -> dict[str, str]:
        return dict(self.values)


def scenario(**values: str) -> Scenario:
    return Scenario(tuple(values.items()))


ROLLOUT_STREAM = 1  # the second word of a rollout's placement seed (a demonstration's is the seed alone)


def scenario_for_seed(split: dict[Scenario, int], seed: int, shuffle_seed: int = 0) -> Scenario:
    """The scenario of episode `seed` under a split table: every run of len(split) consecutive
    seeds (the table's total) reproduces the table's counts exactly, in a fixed shuffled order."""
    deck = [s for s, n in split.items() for _ in range(n)]
    order = np.random.default_rng(shuffle_seed).permutation(len(deck))
    return deck[int(order[seed % len(deck)])]


def pose7(pos: np.ndarray, xmat: np.ndarray) -> list[float]:
    """x, y, z, qw, qx, qy, qz of a body (for JSON)."""
    import mujoco

    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(xmat, float).reshape(9))
    return [float(v) for v in (*pos, *quat)]


class SimTask(ABC):
    name: ClassVar[str]
    Params: ClassVar[type]  # dataclass of the task's `sim:` settings
    #: scenario -> demonstrations and -> rollouts, as in the paper's appendix tables
    demo_split: ClassVar[dict[Scenario, int]]
    rollout_split: ClassVar[dict[Scenario, int]]
    #: the task's expert plan for operator=scripted ("package.module:Class" of an
    #: operators.expert_plan.ExpertPlan), or None where the task has none
    expert: ClassVar[str | None] = None

    def __init__(self, task_cfg):
        self.cfg = task_cfg
        sim = task_cfg.get("sim") if task_cfg is not None else None
        try:
            merged = OmegaConf.merge(OmegaConf.structured(self.Params), sim or {})
        except OmegaConfBaseException as err:
            key = getattr(err, "full_key", None)
            where = f"task.sim.{key}" if key else "task.sim"
            raise TaskConfigError(f"{where}: {str(err).splitlines()[0]}") from None
        for number in numbers(merged):  # each finite and inside the range its Params comment gives
            why = problem(number, merged)
            if why:
                raise TaskConfigError(f"task.sim.{number.where}: {why}")
        self.params = OmegaConf.to_object(merged)
        self.seed: int = 0
        self.current: Scenario | None = None

    # -- the world
    @abstractmethod
    def build(self, spec, scene) -> None:
        """Add the task's bodies to the MjSpec (the robot is already in it)."""

    @abstractmethod
    def bind(self, scene) -> None:
        """Look up ids in the compiled model."""

    @abstractmethod
    def place(self, scene, rng: np.random.Generator, which: Scenario) -> None:
        """Put the objects of this scenario where the episode starts (qpos, mocap, colours)."""

    def reset(self, scene, seed: int, split: str = "demo") -> Scenario:
        """Robot at home, objects placed for episode `seed` (deterministic). A rollout's
        placement comes from its own stream of random numbers, so rollout `seed` never repeats
        the placement a demonstration of the same number was recorded in (held-out episodes)."""
        self.seed = int(seed)
        self.current = scenario_for_seed(self.demo_split if split == "demo" else self.rollout_split, self.seed)
        scene.home()
        self.place(scene, np.random.default_rng(self.seed if split == "demo" else [self.seed, ROLLOUT_STREAM]), self.current)
        import mujoco

        mujoco.mj_forward(scene.m, scene.d)
        return self.current

    # -- scoring and privileged state
    @abstractmethod
    def success(self, scene) -> bool:
        """The task's success check on the current physics state."""

    @abstractmethod
    def objects(self, scene) -> dict[str, list[float]]:
        """Privileged object poses (name -> x, y, z, qw, qx, qy, qz, world frame) for an expert."""

    def report(self, scene) -> str:
        return to_json({"task": self.name, "seed": self.seed,
                           "scenario": self.current.as_dict() if self.current else {},
                           "success": bool(self.success(scene)), "objects": self.objects(scene)})
