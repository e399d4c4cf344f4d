"""What `modpack record` and `modpack data check` do with episodes a crash left uncommitted."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from modpack.cli.common import console, fail
from modpack.recording import recovery


def settle_uncommitted(dataset: Path, recover: bool, discard: bool) -> list[str]:
    """Recover or discard every uncommitted episode of `dataset`, as the flags (or, at a
    terminal, the user) say; without either off a terminal, one line and exit 2."""
    if recover and discard:
        raise fail("--recover and --discard exclude each other")
    found = recovery.uncommitted(dataset)
    if not found:
        return []
    names = ", ".join(p.name for p in found)
    if not (recover or discard):
        if not sys.stdin.isatty():
            raise fail(f"{dataset}: {len(found)} episode(s) were not committed (a crash?): {names}; "
                       "run again with --recover (keep what was flushed) or --discard")
        choice = typer.prompt(f"{len(found)} uncommitted episode(s) in {dataset} ({names}): recover or discard?",
                              type=typer.Choice(["recover", "discard"]), default="recover")
        recover, discard = choice == "recover", choice == "discard"
    done = []
    for path in found:
        try:
            if recover:
                summary = recovery.recover(path)
                rows = sum(v for v in summary["rows"].values())
                console.print(f"recovered {path.name}: {len(summary['rows'])} streams, {rows} rows kept")
            else:
                recovery.discard(path)
                console.print(f"discarded {path.name}")
        except OSError as err:
            raise fail(f"{path}: {err.strerror or err}") from None
        done.append(path.name)
    return done
