"""The record stage's terminal side: episode keys, and the recorder's panel in the live view."""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from functools import partial
from typing import Optional

from rich.console import Group
from rich.table import Table
from rich.text import Text

from modpack.runtime.dashboard import Fitted, fmt, make_table

#: key -> (command, outcome) sent on record/control
KEYS = {
    "s": ("start", ""),
    "y": ("stop", "success"), "\r": ("stop", "success"), "\n": ("stop", "success"),
    "f": ("stop", "failure"),
    "d": ("discard", ""),
    "q": ("quit", ""),
}
HELP = "keys: s start | y/Enter stop as success | f stop as failure | d discard | q quit"


class KeyReader:
    """Single key presses from a terminal without Enter (cbreak mode), restored on exit.
    Off a terminal it reads nothing (the bus commands still work)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdin
        self._saved = None

    def __enter__(self) -> "KeyReader":
        try:
            if self.stream.isatty():
                fd = self.stream.fileno()
                self._saved = termios.tcgetattr(fd)
                tty.setcbreak(fd)
        except (OSError, ValueError, termios.error):
            self._saved = None
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)

    def keys(self) -> list[str]:
        if self._saved is None:
            return []
        fd = self.stream.fileno()
        out = []
        while select.select([fd], [], [], 0)[0]:
            data = os.read(fd, 32)
            if not data:
                break
            out.extend(data.decode(errors="ignore").lower())
        return out


def record_panel(report: Optional[dict]) -> Group:
    if report is None:
        return Group(Text("recorder: starting", style="bold"))
    state = report.get("state", "?")
    style = "bold red" if state == "recording" else "bold"
    head = f"recorder: {state}"
    if report.get("episode"):
        head += f" {report['episode']} {fmt(report.get('elapsed_s'))} s"
    head += f" | {len(report.get('done', []))} episodes this run | {fmt(report.get('disk_free_gb'))} GB free"
    parts = [Text(head, style=style)]
    if report.get("message"):
        parts.append(Text(report["message"], style="yellow"))
    if not report.get("unattended"):
        parts.append(Text(HELP, style="dim"))
    streams = report.get("streams") or {}
    if streams:
        table = Table(title="recording streams", title_justify="left")
        for col in ("stream", "rows", "rate Hz", "gaps", "stalls", "state"):
            table.add_column(col, justify="left" if col in ("stream", "state") else "right")
        for name, s in sorted(streams.items()):
            bad = s.get("stalled") or s.get("gaps")
            table.add_row(name, str(s.get("rows")), fmt(s.get("rate_hz")), str(s.get("gaps")), str(s.get("stalls")),
                          Text("stalled" if s.get("stalled") else "ok", style="red" if bad else "green"))
        parts.append(table)
    return Group(*parts)


def episode_line(e: dict, number: Optional[int] = None, total: Optional[int] = None) -> Text:
    """One episode as it closes, for a terminal without the live view (a log, a recipe's
    pipe): `episode_000003: success, 61.2 s, committed (3 of 20)`; `number` is its place in
    this run, `total` the episodes asked for (None: no count, or no "of")."""
    committed = "committed" if e.get("committed") else "NOT committed"
    of = f" of {total}" if total else ""
    count = f" ({number}{of})" if number else ""
    errors = "; ".join(e.get("errors", []))
    line = Text(f"{e['episode']}: {e.get('outcome') or 'unlabelled'}, {fmt(e.get('duration_s'))} s, {committed}{count}")
    if errors or not e.get("committed"):
        line.stylize("red")
        line.append(f": {errors}" if errors else "")
    return line


def _episodes_layout(done: list[dict], errors_apart: bool) -> list:
    """The episodes recorded, one a row; `errors_apart`: each one's errors on a line of its own
    under the table (those that had some) rather than in a column."""
    cols = [("episode", "left", False), ("outcome", "left", False), ("duration s", "left", False),
            ("committed", "left", False), ("stopped by", "left", errors_apart)]
    table = make_table("episodes recorded", cols if errors_apart else cols + [("errors", "left", True)])
    below = []
    for e in done:
        errors = "; ".join(e.get("errors", []))
        row = [e["episode"], str(e.get("outcome") or "unlabelled"), fmt(e.get("duration_s")),
               "yes" if e.get("committed") else Text("no", style="red"), e.get("stopped_by", "")]
        if not errors_apart:
            table.add_row(*row, errors or "-")
            continue
        table.add_row(*row)
        if errors:
            below.append(Text(f"errors in {e['episode']}: {errors}", style="red"))
    return [table, *below]


def episodes_table(done: list[dict]) -> Fitted:
    return Fitted(partial(_episodes_layout, done, False), partial(_episodes_layout, done, True))
