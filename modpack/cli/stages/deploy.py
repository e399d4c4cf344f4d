"""`modpack deploy`: a trained policy drives the robot; in simulation, a seeded evaluation."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import re
from pathlib import Path
from typing import List, Optional

import typer
from omegaconf import OmegaConf
from rich.table import Table

from modpack.cli.common import EXIT_FAILED, OVERRIDES_HELP, console, fail, load_config
from modpack.cli.stages.record import prepare_dataset, run_with_recorder
from modpack.datasets.reader import DatasetError
from modpack.deploy import evaluation
from modpack.deploy.commands import CommandLayout, DeployError
from modpack.deploy.plan import adopt_trained, overrides_for, plan_deploy, rollouts_name, sim_evaluation
from modpack.recording import layout
from modpack.recording.console import episodes_table
from modpack.robots.model import RobotModelError
from modpack.runtime import dashboard, registry
from modpack.runtime.registry import UnknownName

CHECKPOINT = re.compile(r"^(?:deploy\.)?checkpoint=(.*)$")


def read_header(path: str) -> dict:
    """The checkpoint's config and layout, read in a spawned process (torch stays out of this one)."""
    from modpack.policy.errors import PolicyError

    with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        try:
            return pool.submit(_header, path).result()
        except PolicyError as err:
            raise fail(str(err)) from None


def _header(path: str) -> dict:
    from modpack.policy import checkpoint

    return checkpoint.header(path)


def compose_for(overrides: list[str]):
    """(config, checkpoint path, the checkpoint's header) for the user's overrides."""
    found = [m.group(1) for m in map(CHECKPOINT.match, overrides) if m]
    rest = [o for o in overrides if not CHECKPOINT.match(o)]
    if not found or not found[-1]:
        raise fail("deploy needs the policy: checkpoint=PATH (a latest.pt, or the run folder `modpack train` wrote)")
    header = read_header(str(Path(found[-1]).expanduser()))
    trained = OmegaConf.create(header["config"])
    cfg = load_config(overrides_for(trained, rest))
    from modpack.datasets.samples import observation_spec
    from modpack.policy.checkpoint import check_matches
    from modpack.policy.errors import PolicyError

    try:
        adopt_trained(cfg, trained, rest)
        check_matches(header, str(cfg.robot.name), observation_spec(cfg).layout())
        from modpack.robots.model import RobotModel

        RobotModel(cfg.robot)
        CommandLayout(cfg.robot)
    except (DeployError, PolicyError, DatasetError, RobotModelError) as err:
        raise fail(str(err)) from None
    cfg.deploy.checkpoint = header["path"]
    return cfg, header["path"], header


def compose_replay(where: str, overrides: list[str]):
    """(config, (episode folder, seed) of each episode to play back) for `--replay`."""
    from modpack.datasets.samples import episode_samples, observation_spec
    from modpack.deploy import replay_plan

    if any(CHECKPOINT.match(o) for o in overrides):
        raise fail("--replay plays recorded episodes back instead of a policy: drop checkpoint=")
    try:
        root = next((o.split("=", 1)[1] for o in overrides if o.startswith("record.root=")), None)
        chosen = replay_plan.episodes_to_replay(where, root)  # a dataset's name: under record.root, as record wrote it
        recorded = replay_plan.recorded_config(chosen[0])
        cfg = load_config(overrides_for(recorded, overrides))
        replay_plan.adopt_recorded(cfg, recorded, overrides)
        if cfg.episodes:
            chosen = chosen[: int(cfg.episodes)]
        replay_plan.check_alike(chosen, recorded)
        spec = observation_spec(cfg)
        for ep in chosen:  # each must be playable before the robot moves for the first
            episode_samples(ep, spec)
        from modpack.robots.model import RobotModel

        RobotModel(cfg.robot)
        CommandLayout(cfg.robot)
    except (DeployError, DatasetError, RobotModelError) as err:
        raise fail(str(err)) from None
    if not sim_evaluation(cfg):
        raise fail("--replay plays each episode back from its own seeded world: "
                   "it needs the simulated robot (robot.bridge.backend=mujoco)")
    cfg.episodes = len(chosen)
    if cfg.duration is None:  # each rollout as long as the longest recording, and its ramp and settling
        cfg.duration = replay_plan.rollout_duration(chosen, cfg.task.max_episode_s, cfg.deploy.min_ramp_s)
    if not cfg.deploy.rollouts:
        cfg.deploy.rollouts = f"{cfg.task.name}_replays"
    return cfg, replay_plan.seeds(chosen)


def register(app: typer.Typer) -> None:
    @app.command(context_settings={"allow_extra_args": False})
    def deploy(
        overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP + "; checkpoint=PATH is required"),
        recover: bool = typer.Option(False, "--recover", help="Recover rollouts a crash left uncommitted (keep what was flushed)."),
        discard: bool = typer.Option(False, "--discard", help="Delete rollouts a crash left uncommitted."),
        replay: Optional[str] = typer.Option(
            None, "--replay", metavar="DATASET|EPISODE",
            help="No policy: play recorded episodes' actions back, each from its own seeded world, "
                 "through the training data's representation and deploy's playback (the ceiling a "
                 "policy that imitates them perfectly reaches). A dataset (folder or task name) "
                 "replays its successes recorded in simulation; episodes=N the first N."),
    ) -> None:
        r"""Run a trained policy on the robot, recording every rollout; in simulation, evaluate it.

        The robot, its cameras, the task and the action layout come from the checkpoint; an
        override against them is refused. The bridge, the recorder, the policy process (the
        only one with torch) and the chunk player run; each rollout is recorded into the
        dataset <task>_rollouts (deploy.rollouts). Keys as in record: s start a rollout, y/f
        stop it as success/failure, q quit; the robot holds between rollouts. With episodes=N
        in simulation (robot.bridge.backend=mujoco) it runs N seeded rollouts of the task's
        rollout table unattended and prints the success by scenario, saved with a plot in
        deploy.out (default: the checkpoint's folder/eval).
        Example: modpack deploy checkpoint=runs/cloth/latest.pt robot.bridge.backend=mujoco episodes=25
        """
        plays: list = []
        if replay:
            cfg, plays = compose_replay(replay, list(overrides or []))
            path, header = f"replay of {Path(plays[0][0]).parent}", {}
        else:
            cfg, path, header = compose_for(list(overrides or []))
        try:
            registry.followers.get(cfg.robot.bridge.backend)
            evaluating = sim_evaluation(cfg)
            specs = plan_deploy(cfg, path, plays)
        except (UnknownName, RobotModelError, DeployError) as err:
            raise fail(str(err)) from None
        simulated = not cfg.robot.bridge.remote and bool(getattr(registry.followers.get(cfg.robot.bridge.backend), "simulated", False))
        if cfg.episodes and not simulated:
            raise fail("episodes=N runs rollouts unattended, which only a simulated robot may "
                       "(robot.bridge.backend=mujoco evaluates them); on this robot start and stop each rollout with the keys")
        if cfg.episodes and not evaluating:
            console.print(f"[yellow]{cfg.robot.bridge.backend} has no task to score: the rollouts are recorded, "
                          "no success is measured (robot.bridge.backend=mujoco evaluates them)[/]")
        rollouts = layout.dataset_dir(cfg.record.root, rollouts_name(cfg))
        prepare_dataset(rollouts, cfg, recover, discard)
        if cfg.deploy.out:
            out = Path(cfg.deploy.out).expanduser()
        else:
            out = rollouts.with_name(f"{rollouts.name}_eval") if plays else Path(path).parent / "eval"
        what = path if plays else f"{path} (step {header.get('step')})"
        console.print(f"[bold]modpack deploy[/] {what} robot={cfg.robot.name} task={cfg.task.name} -> {rollouts}")
        console.print(f"processes: {', '.join(s.name for s in specs)}")
        report, link = run_with_recorder(cfg, specs)
        console.print(dashboard.summary(report))
        done = (link.report or {}).get("done", [])
        console.print(episodes_table(done) if done else "no rollout was recorded")
        if done:
            task = registry.tasks.get(cfg.task.name)
            order = [s.as_dict() for s in (task.demo_split if plays else task.rollout_split)] if evaluating else []
            result = evaluation.evaluate(rollouts, [d["episode"] for d in done], str(cfg.task.name), path, order)
            json_path, plot_path = evaluation.write(result, out)
            console.print(scenario_table(result))
            console.print(f"evaluation: {json_path}\nplot: {plot_path}")
        if not report.ok or any(e.get("errors") or not e.get("committed") for e in done):
            raise typer.Exit(EXIT_FAILED)


def scenario_table(result: dict) -> Table:
    table = Table(title=f"{result['task']}: success by scenario")
    table.add_column("scenario")
    table.add_column("success", justify="right")
    table.add_column("rate", justify="right")
    for row in result["by_scenario"]:
        table.add_row(row["label"], f"{row['success']}/{row['total']}", f"{100 * row['success'] / row['total']:.0f} %")
    total = max(1, result["total"])
    table.add_row("[bold]all[/]", f"{result['success']}/{result['total']}", f"{100 * result['success'] / total:.0f} %")
    return table
