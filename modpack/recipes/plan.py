"""A recipe's stages expanded into the steps that run: one per stage, one per variant for the
kinds that run per variant (train/head_cam, train/wrist_cam, ...), in the file's order, each
with the overrides it gets (the recipe's, then the variant's, then the stage's)."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Optional

from modpack.recipes import registry
from modpack.recipes.recipe import Recipe, Stage

#: the variant of a recipe that names none
DEFAULT_VARIANT = "default"


@dataclass
class Step:
    id: str
    stage: Stage
    kind: registry.StageKind
    variant: Optional[str]  # per-variant kinds only
    overrides: list[str]
    task: str  # the task the overrides select: the dataset's name
    number: int  # 1-based place among the steps

    def spec(self) -> dict:
        """What the step is, as the recipe says it: a step whose spec changed since it ran
        runs again. (A changed needs_person text changes nothing.)"""
        params = dataclasses.asdict(self.stage.params) if dataclasses.is_dataclass(self.stage.params) else {}
        return {"kind": self.kind.name, "variant": self.variant, "overrides": list(self.overrides),
                "options": list(self.stage.options), "params": params}


def task_of(overrides: list[str]) -> str:
    """The task a list of overrides selects (the last task=...), else conf/config.yaml's."""
    for o in reversed(overrides):
        match = re.match(r"^task=([A-Za-z0-9_]+)$", o)
        if match:
            return match.group(1)
    from omegaconf import OmegaConf

    from modpack.paths import conf_dir

    for entry in OmegaConf.load(conf_dir() / "config.yaml").get("defaults", []):
        if hasattr(entry, "get") and entry.get("task"):
            return str(entry.get("task"))
    return "task"


def steps(recipe: Recipe) -> list[Step]:
    variants = recipe.variants or {DEFAULT_VARIANT: []}
    out: list[Step] = []
    for stage in recipe.stages:
        kind = registry.get(stage.kind)()
        for variant in (variants if kind.per_variant else [None]):
            overrides = [*recipe.overrides, *(variants[variant] if variant else []), *stage.overrides]
            out.append(Step(id=f"{stage.id}/{variant}" if variant else stage.id, stage=stage, kind=kind,
                            variant=variant, overrides=overrides, task=task_of(overrides), number=len(out) + 1))
    return out


def consumed(step: Step, all_steps: list[Step]) -> list[Step]:
    """The earlier steps whose outputs `step` reads: of a kind it consumes, and of its variant
    where that kind runs per variant (train/head_cam feeds deploy/head_cam only)."""
    return [s for s in all_steps[:step.number - 1]
            if s.kind.name in step.kind.consumes and (not s.kind.per_variant or s.variant == step.variant)]
