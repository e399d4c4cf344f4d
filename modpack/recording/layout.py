"""The on-disk format of a dataset: the only module that knows where things are.

    <root>/<task>/                    zarr v3 group, attrs {"modpack_dataset": FORMAT, "task": ...}
      episode_000001/                 one group per episode; attrs: provenance, outcome, health
        commit.json                   written last, atomically: the episode is complete
        <stream>/                     one group per stream (e.g. leader/left_arm, camera/head)
          t seq recv <fields...>      arrays of equal length; attrs {"stream", "message", "rows"}

A writer grows a stream's arrays, writes the new rows, then sets the group's `rows`: the rows
every array of the stream holds for sure. An episode without commit.json was cut short; the
recovery (recovery.py) trims each stream to its `rows` and marks the episode recovered.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Optional

import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from modpack.recording import image_codecs
from modpack.recording.columns import Column

FORMAT = 1
COMMIT_FILE = "commit.json"
EPISODE_RE = re.compile(r"^episode_(\d{6})$")
OUTCOMES = ("success", "failure", "discard")


class LayoutError(RuntimeError):
    """A folder that is not what the layout says it should be (one line for the user)."""


def default_root() -> Path:
    """$XDG_DATA_HOME/modpack/datasets (~/.local/share/modpack/datasets)."""
    from modpack.paths import data_home

    return data_home() / "datasets"


def dataset_dir(root: Optional[str], task: str) -> Path:
    return (Path(root).expanduser() if root else default_root()) / task


def open_dataset(path: Path, task: str = "") -> zarr.Group:
    """The dataset group at `path`, created (with its parents) when missing."""
    path.mkdir(parents=True, exist_ok=True)
    if (path / "zarr.json").exists():
        group = zarr.open_group(str(path), mode="r+", zarr_format=3)
        if group.attrs.get("modpack_dataset") is None:
            raise LayoutError(f"{path} is a zarr group but not a modpack dataset")
        return group
    return zarr.open_group(str(path), mode="w", zarr_format=3, attributes={"modpack_dataset": FORMAT, "task": task})


def is_dataset(path: Path) -> bool:
    return "modpack_dataset" in _node(path).get("attributes", {})


def episode_names(dataset: Path) -> list[str]:
    if not dataset.is_dir():
        return []
    return sorted(p.name for p in dataset.iterdir() if p.is_dir() and EPISODE_RE.match(p.name))


def episode_number(name: str) -> int:
    """The number in an episode's name (episode_000012 -> 12)."""
    match = EPISODE_RE.match(name)
    if match is None:
        raise LayoutError(f"'{name}' is not an episode name")
    return int(match.group(1))


def next_episode_name(dataset: Path) -> str:
    names = episode_names(dataset)
    last = int(EPISODE_RE.match(names[-1]).group(1)) if names else 0
    return f"episode_{last + 1:06d}"


def create_episode(dataset: Path, name: str, attrs: dict) -> Path:
    path = dataset / name
    if path.exists():
        raise LayoutError(f"episode {path} exists already")
    zarr.open_group(str(path), mode="w-", zarr_format=3, attributes=attrs)
    fsync_paths([path / "zarr.json", path, dataset])
    return path


RESERVE_FILE = ".reserve"
RESERVE_BYTES = 1 << 20  # held on disk while an episode records, freed to write its metadata and marker


def reserve_space(episode: Path) -> None:
    """Set aside room for the episode's closing metadata, so a disk that fills up during the
    episode still takes its commit marker."""
    fd = os.open(episode / RESERVE_FILE, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        os.posix_fallocate(fd, 0, RESERVE_BYTES)
    except OSError:
        pass  # a disk already too full for it: the floor check (record.min_free_gb) comes first
    finally:
        os.close(fd)


def release_space(episode: Path) -> None:
    (episode / RESERVE_FILE).unlink(missing_ok=True)


def episode_attrs(path: Path) -> dict:
    try:
        return dict(json.loads((path / "zarr.json").read_text()).get("attributes", {}))
    except (OSError, ValueError) as err:
        raise LayoutError(f"{path.name}: unreadable episode metadata ({err})") from None


def update_episode_attrs(path: Path, attrs: dict) -> None:
    group = zarr.open_group(str(path), mode="r+", zarr_format=3)
    group.attrs.update(attrs)
    fsync_paths([path / "zarr.json"])


def is_committed(path: Path) -> bool:
    return (path / COMMIT_FILE).exists()


def read_commit(path: Path) -> dict:
    return json.loads((path / COMMIT_FILE).read_text())


def write_commit(path: Path, summary: dict) -> None:
    """The commit marker: written to a temporary file, fsynced, then renamed into place."""
    write_json_atomic(path / COMMIT_FILE, summary)


def write_json_atomic(target: Path, doc: dict) -> None:
    tmp = target.with_name(f".{target.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1, default=str)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)
    fsync_paths([target.parent])


def remove_episode(path: Path) -> None:
    if not EPISODE_RE.match(path.name):
        raise LayoutError(f"{path} is not an episode folder")
    shutil.rmtree(path)


def _syncfs():
    """libc's syncfs(2) where there is one (Linux), else None."""
    try:
        syncfs = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError):
        return None
    syncfs.argtypes = [ctypes.c_int]
    return syncfs


_SYNCFS = _syncfs()


def sync_filesystem(path: Path) -> None:
    """Make everything written to the filesystem that holds `path` durable, in one call.

    A flush of a stream writes a dozen files and folders; an fsync of each costs a journal
    commit apiece (about 1 ms each here, 26 for one joint stream), while syncfs(2) commits the
    lot once. Where there is no syncfs, every filesystem is synced (os.sync). Raises OSError."""
    if _SYNCFS is None:
        os.sync()
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        if _SYNCFS(fd) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err), str(path))
    finally:
        os.close(fd)


def fsync_paths(paths) -> None:
    """fsync files and folders (a folder's fsync makes new entries in it durable)."""
    for p in paths:
        try:
            fd = os.open(p, os.O_RDONLY)
        except FileNotFoundError:
            continue
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# ------------------------------------------------------------------------- streams
def stream_path(episode: Path, stream: str) -> Path:
    return episode.joinpath(*stream.split("/"))


def stored_fill(dtype: np.dtype):
    """The fill value a stream's array of `dtype` is created with: what a shard without its file
    reads as. NaN for floats, a value rows at rest (zeros) never equal: zarrs writes no file for
    a shard of only the fill value (write_pipeline.write_skipped_shards), so zeros as the fill
    would cost a second write of every resting shard at every flush. Other kinds keep zarr's
    default (0, False, "")."""
    return np.nan if np.dtype(dtype).kind == "f" else None


def create_stream(episode: Path, stream: str, message: str, columns: list[Column], chunk_rows: int,
                  shard_rows: int, image_codec: str, image_quality: int) -> zarr.Group:
    """The stream's group and one empty array per column."""
    root = zarr.open_group(str(episode), mode="r+", zarr_format=3)
    group = root.require_group(stream)
    for col in columns:
        inner = tuple(max(1, d) for d in col.shape)  # a chunk needs a non-zero size (an arm without gripper: shape (0,))
        if col.kind in ("image", "depth"):
            chunks = (1, *inner)
            shards = (max(1, shard_rows), *inner)
            if col.kind == "image":
                serializer = image_codecs.image_codec(image_codec, image_quality)
                compressors = [Crc32cCodec()]
            else:
                serializer, compressors = "auto", [ZstdCodec(level=3), Crc32cCodec()]
        else:
            chunks = (chunk_rows, *inner)
            shards = (chunk_rows * max(1, shard_rows // chunk_rows), *inner)
            serializer, compressors = "auto", [ZstdCodec(level=3), Crc32cCodec()]
        # write_empty_chunks: every row is data (zarr would compare each chunk with the fill value)
        kwargs = dict(name=col.name, shape=(0, *col.shape), chunks=chunks, shards=shards,
                      compressors=compressors, fill_value=stored_fill(col.dtype), config={"write_empty_chunks": True})
        if col.kind == "text":
            group.create_array(dtype=str, **{k: v for k, v in kwargs.items() if k not in ("shards", "compressors")})
        else:
            group.create_array(dtype=col.dtype, serializer=serializer, **kwargs)
    # Named a stream only once every array exists: a crash in between leaves a group that
    # stream_groups() does not list and recovery removes.
    group.attrs.update({"stream": stream, "message": message, "rows": 0,
                        "columns": {c.name: c.kind for c in columns}})
    return group


def unfinished_stream_dirs(episode: Path) -> list[Path]:
    """Folders of streams whose creation a crash interrupted (arrays, but no stream attrs)."""
    out = []
    for meta in episode.rglob("zarr.json"):
        folder = meta.parent
        if folder == episode:
            continue
        doc = _node(folder)
        if doc.get("node_type") == "group" and "stream" not in doc.get("attributes", {}):
            if any(_node(child).get("node_type") == "array" for child in folder.iterdir() if child.is_dir()):
                out.append(folder)
    return out


def _node(folder: Path) -> dict:
    """A zarr node's metadata document ({} where there is none or it does not parse)."""
    try:
        return json.loads((folder / "zarr.json").read_text())
    except (OSError, ValueError):
        return {}


def stream_groups(episode: Path) -> dict[str, zarr.Group]:
    """Every stream group of an episode, by stream name."""
    found: dict[str, zarr.Group] = {}

    def walk(group: zarr.Group) -> None:
        for _, child in group.groups():
            if "stream" in child.attrs:
                found[str(child.attrs["stream"])] = child
            walk(child)

    with warnings.catch_warnings():  # zarr notes the commit marker as a file that is no zarr node
        warnings.filterwarnings("ignore", message=r"Object at (commit\.json|\.reserve) is not recognized")
        walk(zarr.open_group(str(episode), mode="r", zarr_format=3))
    return dict(sorted(found.items()))


def shard_rows(arr: zarr.Array) -> int:
    """Rows one shard of `arr` holds (one chunk, where it has no shards): the unit it is
    written and read in."""
    return arr.shards[0] if arr.shards else arr.chunks[0]


def shard_keys(arr: zarr.Array, start: int, stop: int) -> list[tuple[int, int, str]]:
    """(first row, row past the last, store key) of each shard of `arr` (each chunk, where it
    has no shards) that holds a row of [start, stop). A stream's arrays split only their rows:
    a chunk holds a row's whole value, so the other coordinates are 0. An array whose rows hold
    nothing (an arm without gripper: shape (n, 0)) has no shards."""
    if stop <= start or any(d == 0 for d in arr.shape[1:]):
        return []
    step = shard_rows(arr)
    rest = (0,) * (arr.ndim - 1)
    return [(i * step, (i + 1) * step, arr.metadata.encode_chunk_key((i, *rest)))
            for i in range(start // step, (stop - 1) // step + 1)]


def stream_rows(group: zarr.Group) -> int:
    return int(group.attrs.get("rows", 0))


def stream_arrays(group: zarr.Group) -> dict[str, zarr.Array]:
    return {name: arr for name, arr in group.arrays()}


def read_stream(group: zarr.Group, columns: Optional[list[str]] = None) -> dict[str, np.ndarray]:
    """Every (or the named) column of a stream, its committed rows only."""
    n = stream_rows(group)
    arrays = stream_arrays(group)
    return {name: arrays[name][:n] for name in (columns or arrays)}


def disk_bytes(path: Path) -> int:
    total = 0
    for base, _, files in os.walk(path):
        for f in files:
            try:
                total += os.path.getsize(os.path.join(base, f))
            except OSError:
                pass
    return total
