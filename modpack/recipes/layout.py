"""The results folder of a recipe: the only module that knows where things are in it.

    <out>/data/<task>/                the dataset (record.root=<out>/data)
    <out>/train/<variant>/latest.pt   each variant's run folder and checkpoint
    <out>/eval/<variant>/             each variant's deploy: evaluation.json, rollouts/
    <out>/results.md, success.png     success by variant and scenario
    <out>/.stages/<step>.json, .log   each step's state, and its stderr
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from modpack import paths


def results_folder(out: str | None, name: str, recipe_file: Path) -> Path:
    """The recipe's `out:` (a relative one is taken from the recipe file's folder, so a rerun
    from another folder finds the same results), or $XDG_DATA_HOME/modpack/recipes/<name>."""
    if not out:
        return paths.data_home() / "recipes" / name
    given = Path(out).expanduser()
    return given if given.is_absolute() else (recipe_file.resolve().parent / given)


@dataclass(frozen=True)
class Layout:
    out: Path

    @property
    def data(self) -> Path:
        return self.out / "data"

    def dataset(self, task: str) -> Path:
        return self.data / task

    def train(self, variant: str) -> Path:
        return self.out / "train" / variant

    def checkpoint(self, variant: str) -> Path:
        return self.train(variant) / "latest.pt"

    def eval(self, variant: str) -> Path:
        return self.out / "eval" / variant

    def evaluation(self, variant: str) -> Path:
        return self.eval(variant) / "evaluation.json"

    def rollouts(self, variant: str) -> Path:
        return self.eval(variant) / "rollouts"

    @property
    def results(self) -> Path:
        return self.out / "results.md"

    @property
    def plot(self) -> Path:
        return self.out / "success.png"

    @property
    def stages(self) -> Path:
        return self.out / ".stages"

    def _file(self, step_id: str, suffix: str) -> Path:
        return self.stages / (step_id.replace("/", "__") + suffix)

    def state(self, step_id: str) -> Path:
        return self._file(step_id, ".json")

    def log(self, step_id: str) -> Path:
        return self._file(step_id, ".log")

    @property
    def lock(self) -> Path:
        return self.stages / "lock"
