"""`modpack data view`: one episode as a Rerun recording.

Cameras (RGB, depth) as images, leader against follower joint plots per arm (leader/<arm>,
cmd/<arm>, state/<arm>), the base path (state/base against cmd/base) and the head target.
Everything is on the episode's own time line, `time` (s from the episode's start, on the
common clock of datasets/sync.py), so the viewer's scrubber moves all of them together.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np

from modpack.datasets import sync
from modpack.datasets.reader import Episode

TIMELINE = "time"


def _times(ep: Episode, stream: str, t0: float) -> np.ndarray:
    return sync.read_times(ep, stream) - t0


def _plot(rr, path: str, times: np.ndarray, values: np.ndarray) -> None:
    values = np.asarray(values, float).reshape(len(times), -1)
    for j in range(values.shape[1]):
        rr.send_columns(f"{path}/{j}", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                        columns=rr.Scalars.columns(scalars=values[:, j]))


def log_episode(ep: Episode, save: Optional[Path] = None, spawn: bool = False, max_fps: float = 10.0,
                progress: Optional[Callable[[str], None]] = None) -> None:
    import rerun as rr

    rr.init(f"modpack/{ep.path.parent.name}/{ep.name}", spawn=spawn)
    if save is not None:
        rr.save(str(save))
    starts = [float(sync.read_times(ep, s)[0]) for s in ep.streams if ep.rows(s)]
    t0 = min(starts) if starts else 0.0
    for stream in ep.streams:
        n = ep.rows(stream)
        if not n:
            continue
        columns = ep.columns(stream)
        times = _times(ep, stream, t0)
        if "image" in columns or "depth" in columns:
            column = "image" if "image" in columns else "depth"
            arr = ep.array(stream, column)
            keep = _decimate(times, max_fps)
            for i in keep:
                rr.set_time(TIMELINE, duration=float(times[i]))
                frame = arr[int(i)]
                rr.log(stream, rr.Image(frame) if column == "image" else rr.DepthImage(frame, meter=1000.0))
        else:
            for column, kind in columns.items():
                if kind != "value":
                    continue
                values = np.asarray(ep.array(stream, column)[:n])
                if values.dtype == bool:
                    values = values.astype(float)
                if values.size:
                    _plot(rr, f"plots/{stream}/{column}", times, values)
            if stream in ("state/base",) and "pose" in columns:
                pose = np.asarray(ep.array(stream, "pose")[:n], float)
                rr.log("base/path", rr.LineStrips2D([pose[:, :2]]), static=True)
        if progress:
            progress(stream)
    if "cmd/base" in ep.streams and ep.rows("cmd/base"):
        n = ep.rows("cmd/base")
        xy = np.stack([ep.array("cmd/base", "x")[:n], ep.array("cmd/base", "y")[:n]], axis=1)
        rr.log("base/target", rr.LineStrips2D([xy]), static=True)
    if save is not None:
        rr.disconnect()


def _decimate(times: np.ndarray, max_fps: float) -> list[int]:
    """Frame indices at most `max_fps` apart (the viewer needs no more to scrub)."""
    keep, last = [], -np.inf
    for i, t in enumerate(times):
        if t - last >= 1.0 / max_fps:
            keep.append(i)
            last = t
    return keep
