"""Recipes: the paper's workflow (calibrate, record, train, deploy) as one declarative file,
run end to end and resumably by `modpack run`.

recipe.py loads and checks a recipe file, registry.py and kinds.py are the stage kinds,
plan.py expands stages into steps (one per variant where a kind runs per variant),
layout.py is the results folder, state.py each step's state, command.py one step's child
process, runner.py the resumable run, results.py the evaluation summary and plot."""

from modpack.recipes.recipe import Recipe, RecipeError, load
from modpack.recipes.runner import Runner

__all__ = ["Recipe", "RecipeError", "Runner", "load"]
