"""`modpack run`: a recipe (recipes/*.yaml) end to end and resumably (modpack.recipes)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from modpack.cli.common import console, err_console, fail
from modpack.config.compose import did_you_mean


def recipe_file(given: str) -> Path:
    """A recipe given as a file, or by the name of a shipped one (cloth_sim: recipes/cloth_sim.yaml)."""
    from modpack import paths

    path = Path(given).expanduser()
    if path.is_file():
        return path
    try:
        shipped = {p.stem: p for p in sorted(paths.recipes_dir().glob("*.yaml"))}
    except FileNotFoundError:
        shipped = {}
    if given in shipped:
        return shipped[given]
    names = list(shipped)
    raise fail(f"no recipe file {given} (shipped recipes, by name: {', '.join(names) or 'none'})"
               f"{did_you_mean(path.stem, names)}")


def register(app: typer.Typer) -> None:
    @app.command(context_settings={"allow_extra_args": False})
    def run(
        recipe: str = typer.Argument(..., help="A recipe file (YAML), or the name of a shipped one (cloth_sim, box_sim, cloth_real)."),
        force: bool = typer.Option(False, "--force", help="Rerun every step, done or not (a dataset is kept aside, never deleted; run folders and evaluations are replaced)."),
        dry_run: bool = typer.Option(False, "--dry-run", help="Print each step's command and whether it is done (skipped) or runs, and check the overrides; run nothing."),
        rerun: Optional[List[str]] = typer.Option(None, "--rerun", help="Run this step afresh, done or not, and what reads from it (its id, e.g. train/head_cam, or a stage's for all its variants); repeat for several."),
        confirm: Optional[List[str]] = typer.Option(None, "--confirm", help="A step that needs a person is done or may start (its id, e.g. calibrate_arms); repeat for several."),
        variant: Optional[List[str]] = typer.Option(None, "--variant", help="Train and evaluate only this policy variant (e.g. head_cam; repeat for several; default: all). A later run without it goes on with the others."),
    ) -> None:
        r"""Run a recipe's stages (calibrate, record, train, deploy) in order, resumably.

        Each stage runs as its own modpack command with the recipe's overrides; its results go
        to the recipe's results folder (out:, default $XDG_DATA_HOME/modpack/recipes/<name>): data/<task>,
        train/<variant>/latest.pt, eval/<variant>/evaluation.json, results.md and success.png.
        A finished step is skipped unless --force (every step) or --rerun <step>; a failed one
        stops the recipe with its reason, and running it again resumes there. A step that needs a person stops the run
        and says what to do, then how to go on (--confirm <step>). Exit codes: 0 done, 1 a
        step failed, 2 a bad recipe, 3 waiting for a person, 130 stopped.
        Example: modpack run recipes/cloth_sim.yaml --dry-run
        Example: modpack run recipes/cloth_sim.yaml --rerun train/head_cam
        Example: modpack run cloth_sim --variant head_cam
        Example: modpack run recipes/cloth_real.yaml --confirm setup
        """
        from modpack.recipes import RecipeError, Runner, load

        path = recipe_file(recipe)
        try:
            runner = Runner(load(path), recipe, console, err_console, force=force, confirm=confirm, rerun=rerun,
                            variants=variant)
            code = runner.dry_run() if dry_run else runner.run()
        except RecipeError as err:
            raise fail(str(err)) from None
        if code:
            raise typer.Exit(code)
