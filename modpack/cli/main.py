"""The `modpack` command. Each stage is one file in modpack/cli/stages/ with a
`register(app)` function; this file finds them, so adding a stage is adding a file."""

from __future__ import annotations

import importlib
import pkgutil

import typer

from modpack.cli import stages
from modpack.cli.common import OneLineUsage
from modpack.cli.help_text import reflow_app

app = typer.Typer(
    name="modpack",
    cls=OneLineUsage,  # a usage error of any stage (an unknown option, a bad value) is one line, exit 2
    help="Teleoperate a mobile bimanual robot with leader arms, a phone and a headset, on the "
    "real robot or its simulated follower, record demonstrations, train a diffusion policy on "
    "them and deploy it (in simulation, a seeded evaluation).\n\n"
    "Every stage (teleop, record, train, deploy, bridge, calibrate, config, leader) takes Hydra overrides as "
    "trailing arguments; `data` and the benches take options. For example:\n\n"
    "  modpack teleop robot=arx5 modules=\\[arms,base,head] operator=scripted\n\n"
    "  modpack record robot=arx5 modules=\\[arms,base,head] operator=scripted task=cloth episodes=2 duration=10\n\n"
    "  modpack train task=cloth\n\n"
    "  modpack deploy checkpoint=runs/cloth/latest.pt robot.bridge.backend=mujoco episodes=25",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _register_stages() -> None:
    for info in sorted(pkgutil.iter_modules(stages.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{stages.__name__}.{info.name}")
        module.register(app)


_register_stages()
reflow_app(app)  # each paragraph of a command's help wraps at the terminal's width


def _die_with_runner() -> None:
    """A recipe step (MODPACK_DIE_WITH=<runner pid>) gets SIGTERM when the runner dies."""
    import os

    runner = os.environ.pop("MODPACK_DIE_WITH", None)
    if not runner or not runner.isdigit():
        return
    from modpack.runtime.process import die_with

    if not die_with(int(runner)):
        raise SystemExit(143)


def main() -> None:
    _die_with_runner()
    app()


if __name__ == "__main__":
    main()
