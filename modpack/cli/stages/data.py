"""`modpack data`: list, inspect, check, label, remove, view and export recorded episodes."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.progress import Progress
from rich.table import Table
from rich.text import Text

from modpack.cli.common import EXIT_FAILED, console, fail
from modpack.cli.recovery import settle_uncommitted
from modpack.datasets.reader import Dataset, DatasetError, Episode, resolve_dataset
from modpack.recording import layout
from modpack.runtime.dashboard import fmt

ROOT_HELP = "Folder that holds the datasets (default: record.root, $XDG_DATA_HOME/modpack/datasets)."
DATASET_HELP = "A dataset: a task name under the root (e.g. cloth) or a folder."

data_app = typer.Typer(help="Recorded datasets: ls, info, check, label, rm, view, export.", no_args_is_help=True)


def _open(dataset: str, root: Optional[str]) -> Dataset:
    try:
        return Dataset(resolve_dataset(dataset, root, None))
    except DatasetError as err:
        raise fail(str(err)) from None


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return str(n)


@data_app.command("ls")
def ls(dataset: Optional[str] = typer.Argument(None, help=DATASET_HELP + " Without it: every dataset under the root."),
       root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """List datasets (no argument) or the episodes of one dataset."""
    if dataset is None:
        base = Path(root).expanduser() if root else layout.default_root()
        found = sorted(p for p in base.iterdir() if layout.is_dataset(p)) if base.is_dir() else []
        if not found:
            console.print(f"no datasets under {base}")
            return
        table = Table(title=f"datasets under {base}", title_justify="left")
        for col in ("dataset", "episodes", "committed", "success"):
            table.add_column(col)
        for path in found:
            eps = Dataset(path).episodes()
            table.add_row(path.name, str(len(eps)), str(sum(e.committed for e in eps)),
                          str(sum(e.committed and e.outcome == "success" for e in eps)))
        console.print(table)
        return
    ds = _open(dataset, root)
    table = Table(title=str(ds.path), title_justify="left")
    for col in ("episode", "outcome", "duration s", "streams", "state"):
        table.add_column(col)
    for ep in ds.episodes():
        try:
            state = "committed" if ep.committed and not ep.recovered else "recovered" if ep.committed else "UNCOMMITTED"
            table.add_row(ep.name, ep.outcome or "unlabelled", fmt(ep.duration_s), str(len(ep.attrs.get("streams", []))),
                          Text(state, style="red" if state == "UNCOMMITTED" else ""))
        except DatasetError as err:
            table.add_row(ep.name, "-", "-", "-", Text(str(err), style="red"))
    console.print(table)


@data_app.command("info")
def info(dataset: str = typer.Argument(..., help=DATASET_HELP),
         episode: Optional[str] = typer.Argument(None, help="One episode (name or number); default: every one."),
         root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """Per episode: duration, outcome, size on disk, and per stream its rows, rate and health."""
    ds = _open(dataset, root)
    try:
        episodes = [ds.episode(episode)] if episode else ds.episodes()
    except DatasetError as err:
        raise fail(str(err)) from None
    for ep in episodes:
        try:
            _episode_info(ep)
        except DatasetError as err:
            console.print(f"[red]{ep.name}: {err}[/]")


def _episode_info(ep: Episode) -> None:
    a = ep.attrs
    head = (f"[bold]{ep.name}[/] outcome={ep.outcome or 'unlabelled'} duration={fmt(ep.duration_s)} s "
            f"size={_size(ep.size_bytes())} {'committed' if ep.committed else '[red]UNCOMMITTED[/]'}"
            f"{' (recovered)' if ep.recovered else ''} stopped_by={a.get('stopped_by', '-')} "
            f"robot={a.get('robot')} task={a.get('task')} commit={a.get('git_commit') or '-'}")
    console.print(head)
    table = Table(title_justify="left")
    for col in ("stream", "rows", "rate Hz", "gaps", "stalls", "longest silence s", "age p50 ms", "age p99 ms"):
        table.add_column(col, justify="left" if col == "stream" else "right")
    for stream in ep.streams:
        h = ep.health(stream)
        bad = h.get("stalls") or h.get("gaps") or h.get("error")
        table.add_row(Text(stream, style="red" if bad else ""), str(ep.rows(stream)), fmt(ep.rate_hz(stream)),
                      str(h.get("gaps", "-")), str(h.get("stalls", "-")), fmt(h.get("longest_silence_s"), ".3f"),
                      fmt(h.get("age_p50_ms"), ".2f"), fmt(h.get("age_p99_ms"), ".2f"))
    console.print(table)
    for err in a.get("write_errors") or []:
        console.print(f"[red]write error: {err}[/]")


@data_app.command("check")
def check(dataset: str = typer.Argument(..., help=DATASET_HELP),
          root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP),
          recover: bool = typer.Option(False, "--recover", help="Recover uncommitted episodes (keep what was flushed)."),
          discard: bool = typer.Option(False, "--discard", help="Delete uncommitted episodes.")) -> None:
    """Read back every chunk of every episode; name each one that does not decode."""
    from modpack.datasets.check import check_episode

    ds = _open(dataset, root)
    settle_uncommitted(ds.path, recover, discard)
    episodes = ds.episodes()
    bad = 0
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("checking", total=len(episodes))
        results = []
        for ep in episodes:
            results.append(check_episode(ep))
            progress.advance(task)
    for r in results:
        if r.ok:
            console.print(f"{r.episode}: ok ({r.rows} rows in {r.chunks} shards)")
        else:
            bad += 1
            for p in r.problems:
                console.print(f"[red]{r.episode}: {p}[/]")
    console.print(f"{len(results) - bad} of {len(results)} episodes ok")
    if bad:
        raise typer.Exit(EXIT_FAILED)


@data_app.command("label")
def label(dataset: str = typer.Argument(..., help=DATASET_HELP),
          episode: str = typer.Argument(..., help="Episode name or number."),
          outcome: str = typer.Argument(..., help="success, failure or discard."),
          root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """Set an episode's outcome (e.g. one stopped by Ctrl-C, which is unlabelled)."""
    if outcome not in layout.OUTCOMES:
        raise fail(f"outcome '{outcome}' is not one of {', '.join(layout.OUTCOMES)}")
    ds = _open(dataset, root)
    try:
        ep = ds.episode(episode)
    except DatasetError as err:
        raise fail(str(err)) from None
    if not ep.committed:
        raise fail(f"{ep.name} is not committed: modpack data check {dataset} --recover first")
    layout.update_episode_attrs(ep.path, {"outcome": outcome})
    console.print(f"{ep.name}: outcome {outcome}")


@data_app.command("rm")
def rm(dataset: str = typer.Argument(..., help=DATASET_HELP),
       episodes: List[str] = typer.Argument(..., help="Episode names or numbers."),
       yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask."),
       root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """Delete episodes."""
    ds = _open(dataset, root)
    try:
        targets = [ds.episode(e) for e in episodes]
    except DatasetError as err:
        raise fail(str(err)) from None
    names = ", ".join(e.name for e in targets)
    if not yes:
        if not typer.confirm(f"delete {names} from {ds.path}?", default=False):
            raise typer.Exit(1)
    for ep in targets:
        layout.remove_episode(ep.path)
    console.print(f"deleted {names}")


@data_app.command("view")
def view(dataset: str = typer.Argument(..., help=DATASET_HELP),
         episode: str = typer.Argument(..., help="Episode name or number."),
         save: Optional[Path] = typer.Option(None, "--save", help="Write a .rrd file instead of opening the viewer."),
         max_fps: float = typer.Option(10.0, "--max-fps", help="Camera frames per second kept for the viewer."),
         root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """Show an episode in Rerun: cameras, leader against follower joints, base path, head target."""
    import os

    from modpack.datasets.view import log_episode

    ds = _open(dataset, root)
    try:
        ep = ds.episode(episode)
    except DatasetError as err:
        raise fail(str(err)) from None
    if save is None and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise fail("no display here: write a recording with --save out.rrd and open it with `rerun out.rrd`")
    if save is not None and save.suffix != ".rrd":
        raise fail(f"--save {save}: the file must end in .rrd")
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task(f"logging {ep.name}", total=len(ep.streams))
        log_episode(ep, save=save, spawn=save is None, max_fps=max_fps, progress=lambda _: progress.advance(task))
    if save is not None:
        console.print(f"wrote {save} ({_size(save.stat().st_size)}); open it with: rerun {save}")


@data_app.command("export")
def export(dataset: str = typer.Argument(..., help=DATASET_HELP),
           out: Path = typer.Option(..., "--out", help="Where to write the export (must not exist)."),
           fmt: str = typer.Option("replay-buffer", "--format", help="replay-buffer (diffusion_policy zarr) or lerobot (LeRobot v3)."),
           rate: Optional[float] = typer.Option(None, "--rate", help="Hz of the common clock; default: the task's obs_rate_hz."),
           include: str = typer.Option("success", "--include", help="Outcomes to export, comma-separated (success,failure,unlabelled)."),
           root: Optional[str] = typer.Option(None, "--root", help=ROOT_HELP)) -> None:
    """Export committed episodes to another layout, every stream resampled onto one clock."""
    from omegaconf import OmegaConf

    ds = _open(dataset, root)
    wanted = {w.strip() for w in include.split(",") if w.strip()}
    episodes = [e for e in ds.episodes(committed_only=True) if (e.outcome or "unlabelled") in wanted]
    if not episodes:
        raise fail(f"{ds.path.name}: no committed episode with outcome in {sorted(wanted)}")
    if rate is None:
        rate = float(OmegaConf.select(OmegaConf.create(episodes[0].attrs.get("config", "{}")), "task.obs_rate_hz") or 10.0)
    if not 0 < rate <= 1000:
        raise fail(f"--rate {rate}: must be in (0, 1000] Hz")
    try:
        with Progress(console=console, transient=True) as progress:
            task = progress.add_task(f"exporting {len(episodes)} episodes", total=len(episodes))
            advance = lambda _: progress.advance(task)  # noqa: E731
            if fmt == "replay-buffer":
                from modpack.datasets.export_replay import export_replay_buffer

                result = export_replay_buffer(episodes, out, rate, progress=advance)
            elif fmt == "lerobot":
                from modpack.datasets.export_lerobot import export_lerobot

                result = export_lerobot(episodes, out, rate, progress=advance)
            else:
                raise fail(f"--format {fmt}: one of replay-buffer, lerobot")
    except DatasetError as err:
        raise fail(str(err)) from None
    console.print(f"wrote {out}: {result['episodes']} episodes, {result['rows']} rows at {rate:g} Hz")


def register(app: typer.Typer) -> None:
    app.add_typer(data_app, name="data")
