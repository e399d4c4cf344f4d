"""`modpack teleop`: run the bridge, the enabled modules and the operator, with a live dashboard."""

from __future__ import annotations

from typing import List, Optional

import typer
from rich.live import Live

from modpack.bus import BusError
from modpack.cli.common import EXIT_FAILED, OVERRIDES_HELP, console, fail, load_config
from modpack.robots.model import RobotModelError
from modpack.runtime import dashboard, registry
from modpack.runtime.plan import MissingDevice, plan_teleop
from modpack.runtime.registry import UnknownName
from modpack.runtime.supervisor import Supervisor


def register(app: typer.Typer) -> None:
    @app.command(context_settings={"allow_extra_args": False})
    def teleop(overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP)) -> None:
        """Teleoperate: start the robot bridge and the enabled modules, show a live dashboard.

        Runs until Ctrl-C (or `duration=` seconds), then prints a summary of every stream.
        Example: modpack teleop robot=arx5 operator=scripted duration=10
        """
        cfg = load_config(overrides)
        try:
            from modpack.robots.model import RobotModel

            RobotModel(cfg.robot)  # a broken URDF or group fails here, before any process starts
            registry.followers.get(cfg.robot.bridge.backend)
            specs = plan_teleop(cfg)
        except (UnknownName, RobotModelError, MissingDevice) as err:
            raise fail(str(err)) from None
        if not specs:
            raise fail("nothing to run: the bridge is remote and no module or scripted operator is enabled")
        names = ", ".join(s.name for s in specs)
        console.print(f"[bold]modpack teleop[/] robot={cfg.robot.name} processes: {names}")
        show_live = bool(cfg.dashboard) and console.is_terminal
        try:
            if show_live:
                with Live(console=console, refresh_per_second=4, transient=True) as live:
                    sup = Supervisor(cfg, specs, on_tick=lambda s: live.update(dashboard.live_view(s)))
                    report = sup.run(cfg.duration)
            else:
                report = Supervisor(cfg, specs).run(cfg.duration)
        except BusError as err:
            raise fail(str(err)) from None
        console.print(dashboard.summary(report))
        if not report.ok:
            raise typer.Exit(EXIT_FAILED)
