"""Stage kinds by name: each kind is a class registered with `@stage_kind("name")` (kinds.py
holds the built-in ones; another package registers its own through the `modpack.recipe_stages`
entry point), so adding a kind is adding a class, and nothing branches on names.

A kind says what command a stage runs (`modpack <stage> <overrides>`), which override keys the
runner sets for it (`owned`), what it reads from earlier stages (`consumes`), whether its
outputs are there, and how it resumes after a cut or failed run (`plan`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, ClassVar, Optional

from modpack.runtime.registry import Registry

if TYPE_CHECKING:
    from modpack.recipes.layout import Layout
    from modpack.recipes.plan import Step
    from modpack.recipes.recipe import Stage

KINDS: Registry = Registry("recipe stage kind", "modpack.recipe_stages")


def stage_kind(name: str) -> Callable[[type["StageKind"]], type["StageKind"]]:
    def add(cls: type[StageKind]) -> type[StageKind]:
        cls.name = name
        return KINDS.register(name)(cls)

    return add


def _load_builtin() -> None:
    from modpack.recipes import kinds  # noqa: F401  (registers the built-in kinds)


def names() -> list[str]:
    _load_builtin()
    return KINDS.names()


def get(name: str) -> type["StageKind"]:
    _load_builtin()
    return KINDS.get(name)


@dataclass
class Plan:
    """What running a step means now: the command's words after `modpack` (None: nothing to
    run, the step is done once planned), lines telling the user what resumes or is replaced,
    and folders to remove (moved, for a dataset) before it runs."""

    words: Optional[list[str]]
    notes: list[str] = field(default_factory=list)
    remove: list = field(default_factory=list)  # paths deleted before the run
    move: list = field(default_factory=list)  # (path, new path) renamed before the run


class StageKind:
    name: ClassVar[str] = ""
    #: runs once per variant (train/<variant>), else once
    per_variant: ClassVar[bool] = False
    #: kinds whose outputs it reads: when one of them runs again, this one is stale
    consumes: ClassVar[tuple[str, ...]] = ()
    #: override keys the runner sets for this kind, and why (a recipe may not set them)
    owned: ClassVar[dict[str, str]] = {}
    #: it runs a `modpack` command (a person step does not)
    runs_command: ClassVar[bool] = True

    @dataclass
    class Params:  # the kind's own fields in a stage (a dataclass); none by default
        pass

    @classmethod
    def check_stage(cls, stage: "Stage") -> Optional[str]:
        """A problem with the stage's fields taken together (one line), or None."""
        return None

    def needs_person(self, step: "Step") -> Optional[str]:
        """What the person must do before the step runs, or None when it runs unattended."""
        return step.stage.needs_person

    def missing(self, step: "Step", layout: "Layout") -> Optional[str]:
        """Why a step whose state says done is not done after all (an output is gone), or None."""
        return None

    def plan(self, step: "Step", layout: "Layout", why: str) -> Plan:
        """The command to run now. `why` says why the step runs: new, force, interrupted,
        failed, waiting, incomplete, changed or dependency (a stage it consumes ran again)."""
        raise NotImplementedError

    def check_overrides(self, step: "Step", layout: "Layout") -> list[str]:
        """The overrides of its command that compose (the runner composes them before it
        starts anything); by default every override of the planned command."""
        words = self.plan(step, layout, "new").words or []
        return [w for w in words[self.command_words:] if not w.startswith("-")]

    #: how many words of the command name the stage (record: 1; calibrate arms: 2)
    command_words: ClassVar[int] = 1

    def check_config(self, step: "Step", cfg) -> None:
        """Checks of the composed config beyond composing (a device the command leaves unnamed);
        raises ValueError with one line."""

    def finished(self, step: "Step", layout: "Layout") -> Optional[str]:
        """After the command exited 0: None when the step is complete, else what is left (the
        step is then incomplete and the recipe stops)."""
        return None

    def summary(self, step: "Step", layout: "Layout") -> str:
        """A few words on what a done step left (its table row)."""
        return ""
