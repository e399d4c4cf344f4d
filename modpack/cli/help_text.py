"""Commands' help as prose that the terminal wraps.

Typer (0.29) keeps a docstring's single line breaks in `--help`, and rich wraps those lines
again at the terminal's width, so a docstring wrapped at 100 columns reads in ragged halves
on an 80-column terminal. `reflow_app` joins each paragraph's lines before Typer reads them,
keeping a line of its own where one means it: an `Example:`, a list item (`- `, `* `) or an
indented line."""

from __future__ import annotations

import inspect
from typing import Optional

import typer

_OWN_LINE = ("Example:", "- ", "* ")


def _own_line(line: str) -> bool:
    return line.startswith(_OWN_LINE) or line[:1].isspace()


def reflow(text: Optional[str]) -> Optional[str]:
    """`text` with each paragraph's lines joined by spaces, except the lines that stand alone."""
    if not text:
        return text
    paragraphs = []
    for paragraph in inspect.cleandoc(text).split("\n\n"):
        lines: list[str] = []
        for line in paragraph.split("\n"):
            if lines and line.strip() and not _own_line(line) and not _own_line(lines[-1]):
                lines[-1] = f"{lines[-1].rstrip()} {line.strip()}"
            else:
                lines.append(line.rstrip())
        paragraphs.append("\n".join(lines))
    return "\n\n".join(paragraphs)


def reflow_app(app: typer.Typer) -> None:
    """Reflow the help of `app`, its commands and its command groups, recursively."""
    app.info.help = reflow(app.info.help)
    for command in app.registered_commands:
        command.help = reflow(command.help or inspect.getdoc(command.callback))
    for group in app.registered_groups:
        group.help = reflow(group.help)
        if group.typer_instance is not None:
            reflow_app(group.typer_instance)
