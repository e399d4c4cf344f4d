"""Episodes a crash left without their commit marker: find them, recover or discard them.

Recovering trims every stream to the rows its writer had flushed (`rows`, set after the data
it names), removes the temporary files of an interrupted write, gives a file to a shard of only
the fill value that a crash left without one, and writes the marker with `recovered: true`. Nothing committed is ever touched.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import zarr

from modpack.recording import layout, write_pipeline


def uncommitted(dataset: Path) -> list[Path]:
    return [dataset / n for n in layout.episode_names(dataset) if not layout.is_committed(dataset / n)]


#: files an interrupted write leaves beside the file it was to replace: zarr-python's
#: LocalStore writes `name.<uuid>.partial`, object_store (zarrs, write_pipeline.py) `name#N`
#: (no zarr key of an episode holds a '#')
PARTIAL_FILES = ("*.partial", "*#*")


def _remove_partials(episode: Path) -> int:
    removed = 0
    for pattern in PARTIAL_FILES:
        for path in episode.rglob(pattern):
            if path.is_file():
                path.unlink(missing_ok=True)
                removed += 1
    return removed


def recover(episode: Path) -> dict:
    """Trim every stream to its flushed rows; commit the episode marked recovered."""
    layout.release_space(episode)
    partials = _remove_partials(episode)
    for folder in layout.unfinished_stream_dirs(episode):
        shutil.rmtree(folder)
    rows = {}
    last_recv = None
    if (episode / "zarr.json").exists():
        for stream, group in layout.stream_groups(episode).items():
            writable = zarr.open_group(str(layout.stream_path(episode, stream)), mode="r+", zarr_format=3)
            n = layout.stream_rows(writable)
            arrays = dict(writable.arrays())
            for arr in arrays.values():
                if arr.shape[0] != n:
                    arr.resize((n, *arr.shape[1:]))
            # zarrs replaces a shard that comes to hold only the fill value by no file, and the
            # writer gives it one after the write: a crash in between leaves it without
            write_pipeline.write_skipped_shards(layout.stream_path(episode, stream), arrays, 0, n)
            rows[stream] = n
            if n and "recv" in arrays:
                t = float(writable["recv"][n - 1])
                last_recv = t if last_recv is None else max(last_recv, t)
        attrs = layout.episode_attrs(episode)
    else:  # the crash came before the episode's own metadata was written
        zarr.open_group(str(episode), mode="w", zarr_format=3, attributes={"modpack_episode": 1})
        attrs = {}
    started = attrs.get("started_monotonic")
    duration = None if started is None or last_recv is None else round(last_recv - started, 4)
    summary = {"episode": episode.name, "outcome": attrs.get("outcome"), "recovered": True,
               "recovered_wall": time.time(), "rows": rows, "partial_files_removed": partials,
               "duration_s": duration, "write_errors": attrs.get("write_errors", [])}
    layout.update_episode_attrs(episode, {"state": "recovered", "recovered": True,
                                          "stopped_by": attrs.get("stopped_by") or "crash",
                                          "duration_s": duration})
    layout.write_commit(episode, summary)
    return summary


def discard(episode: Path) -> None:
    layout.remove_episode(episode)
