"""What every stage shares: composing the config from trailing overrides, and turning
known failures into one line on stderr and a non-zero exit."""

from __future__ import annotations

import contextlib
import sys
from typing import Iterator, Sequence

import typer
from rich.console import Console
from rich.markup import escape

from modpack.config import ConfigError, compose

# Tables stay readable when the output goes to a file or a CI log (no terminal width there).
console = Console() if Console().is_terminal else Console(width=160)
err_console = Console(stderr=True)

#: Exit code for bad input (config, arguments, files).
EXIT_BAD_INPUT = 2
#: Exit code for a run that started but failed (a process died, hardware fault).
EXIT_FAILED = 1

OVERRIDES_HELP = "Hydra overrides, e.g. robot=rby1m modules=\\[arms,head] gains=soft"  # \\[: a bracket, not rich markup


def fail(message: str, code: int = EXIT_BAD_INPUT) -> "typer.Exit":
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


def load_config(overrides: Sequence[str] | None):
    try:
        return compose(list(overrides or []))
    except ConfigError as err:
        raise fail(str(err)) from None


@contextlib.contextmanager
def user_errors(*kinds: type[BaseException]) -> Iterator[None]:
    """Turn the given exception types into one line and exit code 2."""
    try:
        yield
    except kinds as err:
        raise fail(str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__) from None
