"""The built-in stage kinds: calibrate, record, train, deploy and person. Each knows its
command, its outputs in the results folder (layout.py) and how it resumes."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Optional

from modpack.recipes import results
from modpack.recipes.layout import Layout
from modpack.recipes.plan import Step
from modpack.recipes.recipe import Stage
from modpack.recipes.registry import Plan, StageKind, stage_kind


# --------------------------------------------------------------------------- record
@dataclass
class Episodes:
    """A dataset's episodes as a recipe counts them. Complete ones count towards the stage's
    episodes: committed, not recovered after a crash, and ended as a success or a failure (an
    episode cut by a crash, Ctrl-C or a full disk has no outcome; a discarded one is marked
    discard). The others stay in the dataset, set aside."""

    complete: list[str]
    set_aside: list[str]  # committed, but recovered, unlabelled or discarded
    uncommitted: list[str]

    @classmethod
    def of(cls, dataset: Path) -> "Episodes":
        from modpack.datasets.reader import Dataset, DatasetError
        from modpack.recording import layout

        found = cls([], [], [])
        if not (dataset.is_dir() and layout.is_dataset(dataset)):
            return found
        try:
            for e in Dataset(dataset).episodes():
                if not e.committed:
                    found.uncommitted.append(e.name)
                elif e.recovered or e.outcome not in ("success", "failure"):
                    found.set_aside.append(e.name)
                else:
                    found.complete.append(e.name)
        except DatasetError:
            return cls([], [], [])
        return found

    @property
    def any(self) -> int:
        return len(self.complete) + len(self.set_aside) + len(self.uncommitted)


RECORD_KEYS = "in the live view: s starts an episode, y or Enter ends it as a success, f as a failure, d discards it, q quits"


@stage_kind("record")
class Record(StageKind):
    """`modpack record` into <out>/data/<task>, until the dataset holds `episodes` complete
    episodes. A rerun records only the ones left, with --recover: an episode a crash cut is
    kept (marked recovered) and does not count."""

    owned = {"record.root": "the dataset goes to <out>/data/<task>",
             "episodes": "the stage's episodes: field; the runner passes the ones left"}

    @dataclass
    class Params:
        episodes: int = field(metadata={"min": 1, "max": 100000, "help": "how many complete episodes the dataset holds"})
        attended: bool = False  # a person starts and stops each episode (no episodes= is passed); else unattended

    def needs_person(self, step: Step) -> Optional[str]:
        if step.stage.needs_person or not step.stage.params.attended:
            return step.stage.needs_person
        return f"Record {step.stage.params.episodes} demonstrations of the {step.task} task ({RECORD_KEYS})."

    def _count(self, step: Step, layout: Layout) -> Episodes:
        return Episodes.of(layout.dataset(step.task))

    def missing(self, step: Step, layout: Layout) -> Optional[str]:
        have, want = len(self._count(step, layout).complete), step.stage.params.episodes
        return f"{have} of {want} episodes in {layout.dataset(step.task)}" if have < want else None

    def plan(self, step: Step, layout: Layout, why: str) -> Plan:
        dataset, want = layout.dataset(step.task), step.stage.params.episodes
        found = self._count(step, layout)
        out = Plan(words=None)
        if why == "force" and found.any:
            aside = dataset.with_name(f"{dataset.name}.before-{datetime.now():%Y%m%d-%H%M%S}")
            out.move.append((dataset, aside))
            out.notes.append(f"afresh: the dataset {dataset} ({found.any} episodes) is kept as {aside}; "
                             "recording a new one")
            found = Episodes([], [], [])
        if found.uncommitted:
            out.notes.append(f"{', '.join(found.uncommitted)} not committed (cut by a crash): --recover keeps what "
                             "was flushed, marked recovered; a recovered episode does not count")
        left = want - len(found.complete)
        if left <= 0:
            out.notes.append(f"{len(found.complete)} of {want} episodes are there: nothing to record")
            return out
        if found.complete:
            out.notes.append(f"{len(found.complete)} of {want} episodes are there: recording the {left} left")
        if why == "changed" and found.complete:
            out.notes.append("its overrides changed since those episodes were recorded: they are kept "
                             "(--rerun record records a new dataset)")
        count = [] if step.stage.params.attended else [f"episodes={left}"]
        out.words = ["record", *step.overrides, f"record.root={layout.data}", *count, *step.stage.options, "--recover"]
        return out

    def check_config(self, step: Step, cfg) -> None:
        from modpack.runtime.plan import plan_teleop

        if cfg.task is None:
            raise ValueError("record needs a task (task=cloth or task=box): the dataset is named after it")
        if cfg.task.name != step.task:
            raise ValueError(f"task.name={cfg.task.name}: the dataset is named by task= ({step.task}); leave task.name")
        plan_teleop(cfg)  # a device the overrides leave unnamed (MissingDevice, a ValueError)

    def finished(self, step: Step, layout: Layout) -> Optional[str]:
        return self.missing(step, layout)

    def summary(self, step: Step, layout: Layout) -> str:
        found = self._count(step, layout)
        extra = f" (+{len(found.set_aside)} set aside)" if found.set_aside else ""
        n = len(found.complete)
        return f"{n} episode{'' if n == 1 else 's'}{extra} in {layout.dataset(step.task)}"


# --------------------------------------------------------------------------- train
@stage_kind("train")
class Train(StageKind):
    """`modpack train` per variant on the recipe's dataset, into <out>/train/<variant>. A run
    that was cut or failed with a checkpoint resumes (resume=true); when the dataset was
    recorded again since, or with --force or --rerun, the old run is removed and training starts
    afresh."""

    per_variant = True
    consumes = ("record",)
    owned = {"train.dataset": "the recipe's dataset, <out>/data/<task>", "train.out": "<out>/train/<variant>",
             "resume": "the runner resumes a cut run by itself"}

    def missing(self, step: Step, layout: Layout) -> Optional[str]:
        ckpt = layout.checkpoint(step.variant)
        return None if ckpt.is_file() else f"no checkpoint at {ckpt}"

    def plan(self, step: Step, layout: Layout, why: str) -> Plan:
        run, ckpt = layout.train(step.variant), layout.checkpoint(step.variant)
        out = Plan(words=["train", *step.overrides, f"train.dataset={layout.dataset(step.task)}", f"train.out={run}",
                          *step.stage.options])
        if run.exists() and why in ("force", "dependency"):
            out.remove.append(run)
            reason = "afresh" if why == "force" else "the dataset was recorded again since it trained"
            out.notes.append(f"{reason}: removing its run folder {run}{' (its checkpoint)' if ckpt.exists() else ''}")
        elif ckpt.is_file():
            out.words.append("resume=true")
            out.notes.append(f"a checkpoint of its earlier run is there ({ckpt}): resume=true continues it")
        return out

    def check_config(self, step: Step, cfg) -> None:
        if cfg.task is None or cfg.policy is None:
            raise ValueError("train needs a task (task=cloth or task=box) and a policy (policy=diffusion)")

    def summary(self, step: Step, layout: Layout) -> str:
        return str(layout.checkpoint(step.variant))


# --------------------------------------------------------------------------- deploy
@stage_kind("deploy")
class Deploy(StageKind):
    """`modpack deploy` per variant: the variant's checkpoint evaluated in `episodes` rollouts,
    into <out>/eval/<variant> (evaluation.json, rollouts/). It always runs whole: its folder is
    rewritten."""

    per_variant = True
    consumes = ("train",)
    owned = {"checkpoint": "the variant's <out>/train/<variant>/latest.pt", "episodes": "the stage's episodes: field",
             "deploy.out": "<out>/eval/<variant>", "record.root": "the rollouts go to <out>/eval/<variant>/rollouts"}

    @dataclass
    class Params:
        episodes: int = field(default=25, metadata={"min": 1, "max": 100000, "help": "rollouts to evaluate"})

    def missing(self, step: Step, layout: Layout) -> Optional[str]:
        path = layout.evaluation(step.variant)
        return None if path.is_file() else f"no {path}"

    def _runner_overrides(self, step: Step, layout: Layout) -> list[str]:
        """episodes=N runs the rollouts unattended (a simulated robot); with a person at the
        robot they start and stop each rollout with the keys, so no count is passed."""
        unattended = [] if self.needs_person(step) else [f"episodes={step.stage.params.episodes}"]
        return [*unattended, f"record.root={layout.rollouts(step.variant)}"]

    def plan(self, step: Step, layout: Layout, why: str) -> Plan:
        folder = layout.eval(step.variant)
        out = Plan(words=["deploy", f"checkpoint={layout.checkpoint(step.variant)}", f"deploy.out={folder}",
                          *self._runner_overrides(step, layout), *step.overrides, *step.stage.options])
        if folder.exists():
            out.remove.append(folder)
            out.notes.append(f"rewriting {folder} (its evaluation and rollouts)")
        return out

    def check_overrides(self, step: Step, layout: Layout) -> list[str]:
        # checkpoint= names a file the train step has yet to write: the rest is checked
        return [*step.overrides, *self._runner_overrides(step, layout), f"deploy.out={layout.eval(step.variant)}"]

    def finished(self, step: Step, layout: Layout) -> Optional[str]:
        path = layout.evaluation(step.variant)
        if not path.is_file():
            return f"deploy exited 0 but wrote no {path}"
        try:
            results.read_evaluation(path)
        except results.EvaluationError as err:
            return str(err)
        return None

    def summary(self, step: Step, layout: Layout) -> str:
        try:
            e = results.read_evaluation(layout.evaluation(step.variant))
        except results.EvaluationError:
            return ""
        return f"success {e.overall.cell()}"


# --------------------------------------------------------------------------- calibrate
#: what `modpack calibrate <device>` calibrates, and the module it needs
CALIBRATIONS = {"arms": "arms", "webxr": "base"}


@stage_kind("calibrate")
class Calibrate(StageKind):
    """`modpack calibrate <device>`: the leader arms' offsets (arms) or the backpack phone's
    (webxr). Its file goes to the config home, outside the results folder."""

    command_words = 2

    @dataclass
    class Params:
        device: str = field(metadata={"choices": sorted(CALIBRATIONS), "help": "what to calibrate: arms or webxr"})

    def plan(self, step: Step, layout: Layout, why: str) -> Plan:
        return Plan(words=["calibrate", step.stage.params.device, *step.overrides, *step.stage.options])

    def check_overrides(self, step: Step, layout: Layout) -> list[str]:
        module = CALIBRATIONS[step.stage.params.device]
        # as the calibrate commands do: their module is added when the overrides select none
        names_modules = any(o.lstrip("+~").startswith("modules=") for o in step.overrides)
        return list(step.overrides) if names_modules else [*step.overrides, f"modules=[{module}]"]

    def check_config(self, step: Step, cfg) -> None:
        from modpack.runtime import registry

        module = CALIBRATIONS[step.stage.params.device]
        if module not in cfg.modules:
            raise ValueError(f"calibrate {step.stage.params.device} needs the {module} module: add {module} to modules=[...]")
        missing = registry.modules.get(module).missing_devices(cfg)
        if missing:
            raise ValueError(missing[0])


# --------------------------------------------------------------------------- person
@stage_kind("person")
class Person(StageKind):
    """A step only a person can do (power the robot, set the scene): the runner stops there
    with its needs_person text until the person confirms it is done (--confirm <id>)."""

    runs_command = False

    @classmethod
    def check_stage(cls, stage: Stage) -> Optional[str]:
        if not stage.needs_person:
            return "needs_person: missing (what the person must do)"
        if stage.overrides or stage.options:
            return "a person step runs no command: it takes no overrides or options"
        return None

    def plan(self, step: Step, layout: Layout, why: str) -> Plan:
        return Plan(words=None)
