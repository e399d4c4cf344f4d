"""The `modpack` command. Each stage is one file in modpack/cli/stages/ with a
`register(app)` function; this file finds them, so adding a stage is adding a file."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer

from modpack.cli import stages
from modpack.cli.common import OneLineUsage
from modpack.cli.help_text import reflow_app

_cli = typer.Typer(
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


@_cli.callback()
def _group() -> None:
    # a callback keeps `modpack` a group of commands when one stage alone is registered (Typer
    # runs a lone command without its name)
    pass


_registered: set[str] = set()


def _register_stages(argv: list[str] | None = None) -> typer.Typer:
    """Each stage's file registers the command of its own name. A command line that names a
    stage imports that file alone: a stage's imports (zarr, the policy, the benches) cost a
    process start half a second or more, and every `modpack` process would otherwise pay for
    all of them. Anything else (--help, no arguments, a typo) registers every stage, so that the
    help lists them all and a typo is told the names."""
    names = sorted(info.name for info in pkgutil.iter_modules(stages.__path__))
    if argv and argv[0] in names:
        names = [argv[0]]
    for name in names:
        if name not in _registered:
            importlib.import_module(f"{stages.__name__}.{name}").register(_cli)
            _registered.add(name)
    reflow_app(_cli)  # each paragraph of a command's help wraps at the terminal's width
    return _cli


def __getattr__(name: str):
    """`from modpack.cli.main import app`: the app with every stage (tests, tools)."""
    if name == "app":
        return _register_stages()
    raise AttributeError(name)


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
    _register_stages(sys.argv[1:])()


if __name__ == "__main__":
    main()
