"""`modpack record`: teleoperation plus recording, with episode keys in the live view."""

from __future__ import annotations

import json
import shutil
from typing import Callable, List, Optional

import typer
from rich.console import Group
from rich.live import Live

from modpack.bus import BusError
from modpack.cli.common import EXIT_FAILED, OVERRIDES_HELP, console, fail, load_config
from modpack.cli.recovery import settle_uncommitted
from modpack.recording import layout
from modpack.recording.console import KEYS, KeyReader, episode_line, episodes_table, record_panel
from modpack.recording.messages import CONTROL_STREAM, STATUS_STREAM, RecordControl, RecorderStatus
from modpack.recording.plan import recorder_specs
from modpack.robots.model import RobotModelError
from modpack.runtime import dashboard, registry
from modpack.runtime.plan import MissingDevice, expert_plan, plan_teleop
from modpack.runtime.registry import UnknownName
from modpack.runtime.supervisor import Supervisor


class RecorderLink:
    """The record stage's side of the bus, driven from the supervisor's tick: the recorder's
    status in, the operator's keys out as record/control commands."""

    def __init__(self, keys: KeyReader, announce: Optional[Callable[[dict, int], None]] = None):
        self.keys = keys
        self.announce = announce  # called with each episode as it closes and its count so far
        self._announced = 0
        self.report: Optional[dict] = None
        self._sub = None
        self._pub = None

    def tick(self, sup: Supervisor) -> None:
        if sup.bus is None:
            return
        if self._sub is None:
            self._sub = sup.bus.subscribe(STATUS_STREAM, RecorderStatus, self._on_status)
            self._pub = sup.bus.publisher(CONTROL_STREAM, RecordControl)
        for key in self.keys.keys():
            if key in KEYS:
                command, outcome = KEYS[key]
                self._pub.put(RecordControl(command=command, outcome=outcome))
        done = (self.report or {}).get("done", [])
        if self.announce is not None:
            for k in range(self._announced, len(done)):
                self.announce(done[k], k + 1)
            self._announced = max(self._announced, len(done))
        if self.report and self.report.get("state") == "done":
            sup.request_stop(self.report.get("done_reason") or "recorder done")

    def _on_status(self, msg: RecorderStatus) -> None:
        try:
            self.report = json.loads(msg.report)
        except ValueError:
            pass


def prepare_dataset(dataset, cfg, recover: bool, discard: bool) -> None:
    """Settle a crash's uncommitted episodes, make the folder, check the disk (one line, exit 2)."""
    settle_uncommitted(dataset, recover, discard)
    try:
        dataset.mkdir(parents=True, exist_ok=True)
        free = shutil.disk_usage(dataset).free / 1e9
    except OSError as err:
        raise fail(f"cannot use the dataset folder {dataset}: {err.strerror or err}") from None
    if free < float(cfg.record.min_free_gb):
        raise fail(f"only {free:.1f} GB free on {dataset}'s disk (record.min_free_gb={cfg.record.min_free_gb})")


def run_with_recorder(cfg, specs):
    """Run the processes with the episode keys and the recorder's panel in the live view;
    (the supervisor's report, the recorder link with the recorder's last report)."""
    show_live = bool(cfg.dashboard) and console.is_terminal
    run_for = None if cfg.episodes else cfg.duration
    try:
        with KeyReader() as keys:
            # without the live view (a log, a recipe's pipe), one line as each episode closes
            announce = None if show_live else (
                lambda e, n: console.print(episode_line(e, n, cfg.episodes or None)))
            link = RecorderLink(keys, announce)
            if show_live:
                with Live(console=console, refresh_per_second=4, transient=True) as live:
                    def on_tick(sup: Supervisor) -> None:
                        link.tick(sup)
                        # the recorder's panel first: a short terminal crops the bottom
                        live.update(Group(record_panel(link.report), dashboard.live_view(sup)))

                    report = Supervisor(cfg, specs, on_tick=on_tick).run(run_for)
            else:
                report = Supervisor(cfg, specs, on_tick=link.tick).run(run_for)
    except BusError as err:
        raise fail(str(err)) from None
    return report, link


def register(app: typer.Typer) -> None:
    @app.command(context_settings={"allow_extra_args": False})
    def record(
        overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP),
        recover: bool = typer.Option(False, "--recover", help="Recover episodes a crash left uncommitted (keep what was flushed)."),
        discard: bool = typer.Option(False, "--discard", help="Delete episodes a crash left uncommitted."),
    ) -> None:
        r"""Teleoperate and record episodes of every stream into the task's zarr dataset.

        Keys in the live view: s start, y or Enter stop as success, f stop as failure, d discard,
        q quit (the same commands work as bus messages on record/control). With episodes=N it
        records N episodes of duration= seconds by itself.
        Example: modpack record robot=arx5 modules=\[arms,base,head] operator=scripted task=cloth episodes=2 duration=10
        """
        cfg = load_config(overrides)
        if cfg.task is None:
            raise fail("record needs a task (task=cloth or task=box): the dataset is named after it")
        try:
            from modpack.robots.model import RobotModel

            RobotModel(cfg.robot)
            registry.followers.get(cfg.robot.bridge.backend)
            specs = plan_teleop(cfg, episodes=True)
            hold = float(cfg.record.success_hold) if cfg.record.stop_on_success else None
            # after a reset the episode waits for the follower to agree with the operator's devices
            # (the expert's at rest too); not for the sweeping scripted operator (it never rests)
            settle = "rest" if expert_plan(cfg) is not None else None if cfg.operator.kind == "scripted" else "agree"
            recording = recorder_specs(cfg, success_hold=hold, settle=settle)
        except (UnknownName, RobotModelError, MissingDevice) as err:
            raise fail(str(err)) from None
        dataset = layout.dataset_dir(cfg.record.root, cfg.task.name)
        prepare_dataset(dataset, cfg, recover, discard)
        specs = specs + recording
        console.print(f"[bold]modpack record[/] robot={cfg.robot.name} task={cfg.task.name} -> {dataset}")
        console.print(f"processes: {', '.join(s.name for s in specs)}")
        report, link = run_with_recorder(cfg, specs)
        console.print(dashboard.summary(report))
        done = (link.report or {}).get("done", [])
        console.print(episodes_table(done) if done else "no episode was recorded")
        if link.report and link.report.get("message"):
            console.print(f"[yellow]{link.report['message']}[/]")
        if not report.ok or any(e.get("errors") or not e.get("committed") for e in done):
            raise typer.Exit(EXIT_FAILED)
