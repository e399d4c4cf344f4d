"""Run a recipe's steps in order, resumably.

Before anything runs, every step that will run has its overrides composed (and checked as
its stage would: a device a record stage leaves unnamed), so a typo in the last stage stops
the recipe at once, not after hours. Then each step in turn:

- done (its state says done, its outputs are there, the recipe did not change it, and no step
  it reads from ran again since): skipped, unless --force (every step) or --rerun <step>;
- needs a person and not confirmed (--confirm <id>): the runner stops, says what the person
  must do and how to go on (exit 3);
- otherwise its kind plans the command (what resumes, what is replaced), and the command runs
  as a child process; a non-zero exit stops the recipe with the step, the command, the exit
  code and the step's last error line (exit 1). Rerunning resumes from that step.

At the end (and when it stops), the variants' evaluations are summed up in results.md and
success.png."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from dataclasses import dataclass
from typing import Callable, Optional

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from modpack.config.compose import ConfigError, did_you_mean
from modpack.recipes import command, plan, results, state
from modpack.recipes.layout import Layout, results_folder
from modpack.recipes.plan import DEFAULT_VARIANT, Step
from modpack.recipes.recipe import Recipe, RecipeError

EXIT_OK, EXIT_FAILED, EXIT_WAITING, EXIT_STOPPED = 0, 1, 3, 130

#: why a step that is not done runs, from its state's status
WHY = {"running": ("interrupted", "cut short last time (the run stopped while it ran)"),
       "failed": ("failed", "failed last time"), "stopped": ("stopped", "stopped last time (Ctrl-C)"),
       "waiting": ("waiting", "waiting for a person"), "incomplete": ("incomplete", "incomplete last time"),
       "forced": ("force", "--force or --rerun")}


@dataclass
class Decision:
    done: bool
    why: str  # done, new, force, interrupted, failed, stopped, waiting, incomplete, changed, missing, dependency
    reason: str  # for people


def compose_check(step: Step, overrides: list[str]) -> None:
    """Compose a step's overrides as its command will and check the config as its stage does;
    raises ConfigError, ValueError (a missing device) or LookupError, with one line."""
    from modpack.config import compose

    step.kind.check_config(step, compose(overrides))


def _with_variants(recipe: Recipe, chosen: Optional[list[str]]) -> Recipe:
    """The recipe planned with only the `chosen` variants (--variant; all when none is named).
    The results still sum up every variant evaluated so far."""
    if not chosen:
        return recipe
    names = list(recipe.variants)
    for given in chosen:
        if given not in recipe.variants:
            raise RecipeError(f"--variant {given}: {recipe.name} has no variant '{given}' "
                              f"(its variants: {', '.join(names) or 'none'}){did_you_mean(given, names)}")
    return dataclasses.replace(recipe, variants={v: o for v, o in recipe.variants.items() if v in chosen})


class Runner:
    def __init__(self, recipe: Recipe, shown_as: str, console: Console, err: Console, force: bool = False,
                 confirm: Optional[list[str]] = None, rerun: Optional[list[str]] = None,
                 check: Optional[Callable[[Step, list[str]], None]] = None,
                 variants: Optional[list[str]] = None):
        self.recipe, self.shown_as, self.console, self.err = recipe, shown_as, console, err
        self.force, self.confirm, self.rerun = force, list(confirm or []), list(rerun or [])
        self.check = check or compose_check
        self.layout = Layout(results_folder(recipe.out, recipe.name, recipe.path))
        self.steps = plan.steps(_with_variants(recipe, variants))
        self.ran: list[tuple[Step, str]] = []  # (step, what happened) in this run

    def _say(self, markup: str) -> None:
        self.console.print(markup, highlight=False, soft_wrap=True)

    def _warn(self, markup: str) -> None:
        self.err.print(markup, highlight=False, soft_wrap=True)

    # ------------------------------------------------------------------ deciding
    def _forced(self, step: Step) -> Optional[str]:
        if self.force:
            return "--force"
        return "--rerun" if step.id in self.rerun or step.stage.id in self.rerun else None

    def decide(self, step: Step, will_run: set[str] = frozenset()) -> Decision:
        forced = self._forced(step)
        if forced:
            return Decision(False, "force", forced)
        st = state.read(self.layout, step.id)
        if st is None:
            return Decision(False, "new", "not run yet")
        if st.status != "done":
            why, reason = WHY[st.status]
            if st.status in ("failed", "incomplete") and st.error:
                reason += f": {st.error}"
            return Decision(False, why, reason)
        if st.spec != step.spec():
            return Decision(False, "changed", "the recipe changed it since it ran")
        missing = step.kind.missing(step, self.layout)
        if missing:
            return Decision(False, "missing", f"done before, but {missing}")
        started = state.when(st.started)
        for dep in plan.consumed(step, self.steps):
            dep_state = state.read(self.layout, dep.id)
            finished = state.when(dep_state.finished) if dep_state else None
            if dep.id in will_run or (finished and started and finished > started):
                return Decision(False, "dependency", f"{dep.id} {'runs' if dep.id in will_run else 'ran'} again")
        return Decision(True, "done", "done")

    def decide_all(self) -> list[Decision]:
        """Every step's decision as things stand, a step counting as to run when one it reads from runs."""
        will: set[str] = set()
        out = []
        for step in self.steps:
            d = self.decide(step, will)
            if not d.done:
                will.add(step.id)
            out.append(d)
        return out

    # ------------------------------------------------------------------ people
    def _confirmed(self, step: Step) -> bool:
        return step.id in self.confirm or step.stage.id in self.confirm

    def _check_ids(self) -> None:
        """--confirm and --rerun name steps of the recipe (a step's id, or its stage's for all its variants)."""
        gated = [s for s in self.steps if s.kind.needs_person(s)]
        for option, given_ids, among, what in [
                ("--confirm", self.confirm, gated, " that needs a person (those that do: {})"),
                ("--rerun", self.rerun, self.steps, " (its steps: {})")]:
            names = sorted({s.id for s in among} | {s.stage.id for s in among})
            for given in given_ids:
                if given not in names:
                    raise RecipeError(f"{option} {given}: {self.recipe.name} has no step '{given}'"
                                      f"{what.format(', '.join(names) or 'none')}{did_you_mean(given, names)}")

    def _continue_line(self, step: Step) -> str:
        return f"modpack run {self.shown_as} --confirm {step.id}"

    # ------------------------------------------------------------------ checking
    def check_all(self, decisions: list[Decision]) -> None:
        todo = [(s, d) for s, d in zip(self.steps, decisions) if not d.done and s.kind.runs_command]
        seen: dict[tuple, None] = {}
        with self.err.status(f"checking the overrides of {len(todo)} step(s)"):
            for step, d in todo:
                overrides = step.kind.check_overrides(step, self.layout)
                key = (step.kind.name, tuple(overrides))
                if key in seen:
                    continue
                seen[key] = None
                try:
                    self.check(step, overrides)
                except (ConfigError, ValueError, LookupError) as err:
                    line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                    raise RecipeError(f"{self.recipe.path}: {step.stage.where}"
                                      f"{f' variant {step.variant}' if step.variant else ''}: {line}") from None

    # ------------------------------------------------------------------ dry run
    def dry_run(self) -> int:
        self._check_ids()
        decisions = self.decide_all()
        self._say(f"[bold]{escape(self.recipe.name)}[/]: {len(self.steps)} steps, results in "
                  f"{escape(str(self.layout.out))}")
        for step, d in zip(self.steps, decisions):
            head = f"[{step.number}/{len(self.steps)}] {step.id}"
            if d.done:
                what = step.kind.summary(step, self.layout)
                self._say(f"{escape(head)}: done, skipped{escape(f' ({what})' if what else '')}")
                continue
            self._say(f"{escape(head)}: runs ({escape(d.reason)})")
            person = step.kind.needs_person(step)
            if person and not self._confirmed(step):
                self._say(f"    stops first for a person: {escape(person)}")
            p = step.kind.plan(step, self.layout, d.why)
            for note in p.notes:
                self._say(f"    would: {escape(note)}")
            if p.words is not None:
                self._say(f"    {escape(command.shown(p.words))}")
        self.check_all(decisions)
        return EXIT_OK

    # ------------------------------------------------------------------ running
    def run(self) -> int:
        self._check_ids()
        with state.locked(self.layout):
            self.check_all(self.decide_all())
            forced = [s for s in self.steps if self._forced(s)]
            for step in forced:  # a stop before the end leaves the rest to run afresh, too
                state.write(self.layout, state.State(step.id, "forced", spec=step.spec()))
            self.force, self.rerun = False, []
            try:
                return self._run_steps()
            finally:
                self._results()
                self._summary()

    def _write(self, step: Step, status: str, **fields) -> state.State:
        previous = state.read(self.layout, step.id)
        st = state.State(step.id, status, spec=step.spec(), pid=os.getpid(), **fields)
        if previous and status == "done" and not st.started:
            st.started, st.finished = previous.started, previous.finished  # nothing ran: its outputs are as they were
        st.started = st.started or state.now()
        st.finished = st.finished or (state.now() if status != "running" else None)
        state.write(self.layout, st)
        return st

    def _run_steps(self) -> int:
        total = len(self.steps)
        for step in self.steps:
            d = self.decide(step)
            head = f"[{step.number}/{total}] {step.id}"
            if d.done:
                what = step.kind.summary(step, self.layout)
                self._say(f"[dim]{escape(head)}: done, skipped{escape(f' ({what})' if what else '')}[/]")
                self.ran.append((step, "skipped (done)"))
                continue
            self.console.rule(f"[bold]{escape(self.recipe.name)}[/] {escape(head)}", align="left")
            if d.why == "force":
                self._say(f"runs afresh ({escape(d.reason)})")
            elif d.why not in ("new", "waiting"):
                self._say(f"runs again: {escape(d.reason)}")
            person = step.kind.needs_person(step)
            if person and not self._confirmed(step):
                return self._wait_for_person(step, person)
            p = step.kind.plan(step, self.layout, d.why)
            for note in p.notes:
                self._say(escape(note))
            for old, new in p.move:
                old.rename(new)
            for path in p.remove:
                shutil.rmtree(path, ignore_errors=True)
            if p.words is None:
                self._write(step, "done")
                self.ran.append((step, "confirmed" if person else "done (nothing to run)"))
                continue
            code = self._run_command(step, p.words, bool(person))
            if code != EXIT_OK:
                return code
        return EXIT_OK

    def _wait_for_person(self, step: Step, person: str) -> int:
        self._write(step, "waiting")
        self.ran.append((step, "waiting for a person"))
        self._say(f"[bold yellow]needs a person:[/] {escape(person)}")
        self._say(f"then go on with: [bold]{escape(self._continue_line(step))}[/]")
        return EXIT_WAITING

    def _run_command(self, step: Step, words: list[str], attended: bool) -> int:
        shown = command.shown(words)
        self._say(f"[bold]$[/] {escape(shown)}")
        started = state.now()
        self._write(step, "running", command=shown, started=started)
        outcome = command.run(words, self.layout.log(step.id))
        where = f"{step.id} (step {step.number}/{len(self.steps)})"
        again = self._continue_line(step) if attended else f"modpack run {self.shown_as}"
        if outcome.interrupted:
            self._write(step, "stopped", command=shown, started=started, exit_code=outcome.code, error="stopped")
            self.ran.append((step, "stopped"))
            self._warn(f"[bold red]stopped:[/] {escape(where)}; `{escape(again)}` resumes it")
            return EXIT_STOPPED
        if outcome.code != 0:
            error = re.sub(r"^error:\s*", "", outcome.error or "") or "(no error line: see its output above)"
            self._write(step, "failed", command=shown, started=started, exit_code=outcome.code, error=error)
            self.ran.append((step, f"failed (exit {outcome.code})"))
            self._warn(f"[bold red]error:[/] {escape(where)} failed with exit code {outcome.code}: {escape(error)}")
            self._warn(f"  command: {escape(shown)}")
            self._warn(f"  its stderr: {escape(str(self.layout.log(step.id)))}; `{escape(again)}` resumes from "
                       f"this step (--rerun {escape(step.id)} runs it afresh, --force every step)")
            return EXIT_FAILED
        left = step.kind.finished(step, self.layout)
        if left:
            self._write(step, "incomplete", command=shown, started=started, exit_code=0, error=left)
            self.ran.append((step, "incomplete"))
            if attended:
                self._say(f"[bold yellow]not done yet:[/] {escape(where)}: {escape(left)}")
                self._say(f"to go on: [bold]{escape(self._continue_line(step))}[/]")
                return EXIT_WAITING
            self._warn(f"[bold red]error:[/] {escape(where)}: {escape(left)}")
            return EXIT_FAILED
        self._write(step, "done", command=shown, started=started, exit_code=0)
        self.ran.append((step, "done"))
        return EXIT_OK

    # ------------------------------------------------------------------ results
    def _results(self) -> None:
        variants = list(self.recipe.variants) or [DEFAULT_VARIANT]
        files = {v: self.layout.evaluation(v) for v in variants}
        try:
            summary = results.write(files, self.recipe.name, self.layout.results, self.layout.plot)
        except (results.EvaluationError, OSError) as err:
            self._warn(f"[bold red]error:[/] results: {escape(str(err))}")
            return
        if summary is None:
            return
        self._say(f"[bold]success by scenario[/] ({escape(str(self.layout.results))}, {self.layout.plot.name})")
        table = Table()
        table.add_column("scenario")
        for v in summary.variants:
            table.add_column(v, justify="right")
        for name, counts in summary.rows:
            table.add_row(name, *[c.cell() if c else "-" for c in counts])
        self.console.print(table)
        if summary.no_plot:
            self._warn(escape(summary.no_plot))

    def _summary(self) -> None:
        if not self.ran:
            return
        self._say(f"[bold]{escape(self.recipe.name)}[/]: results in {escape(str(self.layout.out))}")
        table = Table()
        for col in ("step", "this run", "state"):
            table.add_column(col)
        for step, what in self.ran:
            table.add_row(step.id, what, step.kind.summary(step, self.layout) if what.startswith(("done", "skipped")) else "")
        self.console.print(table)
