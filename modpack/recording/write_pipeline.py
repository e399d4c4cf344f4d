"""The arrays a writer writes a stream through: zarrs' Rust codec pipeline where it can.

zarr-python's own pipeline spends most of a 500 Hz joint stream's writing time in Python
(about 165 passes of its event loop for one stream's flush); zarrs (zarrs-python) encodes and
stores the same chunks in Rust, in about a fifth of the CPU time (README, Recording). What it
needs here:

- Its store. Given a zarr `LocalStore`, zarrs rewrites a shard file in place (open with
  truncate, then write): a writer killed in between leaves the shard empty, and with it up to
  `record.shard_seconds` of rows, where the recorder promises at most one flush interval.
  Through obstore's `LocalStore` it writes through Rust's object_store, which writes each file
  beside its place (`name#N`) and renames it there, as zarr-python's LocalStore does. Recovery
  removes such staged files (recovery.py).
- No zarr I/O while its settings are in force: `threading.max_workers` also sizes the pool
  zarr-python makes on its next I/O call, which would leave our image codecs (Python, run by
  zarr-python's pipeline in that pool) one thread. The arrays are opened first, and only the
  pipeline of each Array object is chosen under the settings (`with_config` makes it anew).
- RGB frames: our image codecs are Python classes zarrs cannot run; a camera's `image` array
  keeps zarr-python's pipeline, its stamps and depth go through zarrs (in the same flush: one
  pass of zarr's event loop drives both).

The files are plain zarr v3 whichever pipeline wrote them; every reader uses zarr-python's.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import zarr

from modpack.recording import layout

PIPELINES = ("zarrs", "zarr")  # record.write_pipeline
ZARRS_PIPELINE = "zarrs.ZarrsCodecPipeline"
#: chunks one zarrs call encodes at a time (its `threading.max_workers`): the writers are
#: background processes beside the control loops. (zarrs' rayon pool and the tokio runtimes of
#: zarrs and object_store start their own threads, idle between writes; they are watched as
#: the writer's work, runtime/thread_activity.py.)
ZARRS_THREADS = 1
#: every row is data: zarr would otherwise compare each chunk with the fill value first
ARRAY_CONFIG = {"write_empty_chunks": True}


def open_for_writing(group_path: Path, columns: dict[str, str], pipeline: str) -> dict[str, zarr.Array]:
    """The arrays of the stream group at `group_path`, opened to be written: `columns` maps
    each array's name to its column kind (recording/columns.py); RGB frames ("image") always
    go through zarr-python's pipeline, the rest through `pipeline` (record.write_pipeline)."""
    group = zarr.open_group(str(group_path), mode="r+", zarr_format=3)
    arrays = {name: group[name].with_config(ARRAY_CONFIG) for name, kind in columns.items()
              if pipeline == "zarr" or kind == "image"}
    rest = [name for name in columns if name not in arrays]
    if not rest:
        return arrays
    from obstore.store import LocalStore as ObjectLocalStore
    from zarr.storage import ObjectStore

    store = ObjectStore(ObjectLocalStore(prefix=str(group_path)))
    opened = {name: zarr.open_array(store, path=name, mode="r+", zarr_format=3) for name in rest}
    with zarr.config.set({"codec_pipeline.path": ZARRS_PIPELINE, "threading.max_workers": ZARRS_THREADS}), \
            warnings.catch_warnings():
        # zarrs makes its own handle of the obstore store and says so; nothing is shared but the files
        warnings.filterwarnings("ignore", message="Successfully reconstructed a store")
        arrays.update({name: arr.with_config(ARRAY_CONFIG) for name, arr in opened.items()})
    return {name: arrays[name] for name in columns}


def write_skipped_shards(group_path: Path, arrays: dict[str, zarr.Array], start: int, stop: int) -> int:
    """Give a file to each shard that rows [start, stop) went into and zarrs left without one.

    zarrs (zarrs-python 0.2.3) ignores `write_empty_chunks`: it writes no file for a shard
    whose every value is the fill value (a bool column False throughout, a float field NaN
    all along: layout.stored_fill). Those rows read back the same, but a shard file lost later
    (a copy cut short) would read back as the same fill value, and `modpack data check`, which
    names a missing shard file, could not tell the two apart. A shard without its file here holds only the fill value (that is why zarrs
    wrote none), so zarr-python's pipeline writes it so. Returns how many shards it wrote."""
    written = 0
    for name, arr in arrays.items():
        missing = [(a, b) for a, b, key in layout.shard_keys(arr, start, stop)
                   if not (group_path / name / key).is_file()]
        if not missing:
            continue
        own = zarr.open_array(str(group_path / name), mode="r+", zarr_format=3).with_config(ARRAY_CONFIG)
        for a, b in missing:
            b = min(b, own.shape[0])
            own[a:b] = np.full((b - a, *own.shape[1:]), own.fill_value, dtype=own.dtype)
            written += 1
    return written


_OS_ERROR = re.compile(r"\(os error (\d+)\)")


def os_error(err: Exception) -> OSError | None:
    """The operating system's error inside one zarrs or obstore raised, or None where it names
    none: they report a failed file write as their own error whose text holds '(os error N)'
    ('... Unable to copy data to file: No space left on device (os error 28)')."""
    found = _OS_ERROR.search(str(err) or "")
    if found is None:
        return None
    code = int(found.group(1))
    return OSError(code, os.strerror(code))
