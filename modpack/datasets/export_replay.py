"""Export to diffusion_policy's zarr ReplayBuffer layout.

    out.zarr/data/<key>        every episode's rows concatenated, on one clock (`--rate`)
    out.zarr/meta/episode_ends  cumulative row count at the end of each episode

Keys: `timestamp` (s from the episode's start), `action` (robot.action), `camera_<name>`
(RGB, HxWx3 uint8, stored with the export's image codec),
`camera_<name>_depth`, and `<stream>_<field>` for every other stream column
(`state_left_arm_position`, `leader_left_arm_position`, ...). Episodes marked discard or
failure are left out unless asked for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np
import zarr
from omegaconf import OmegaConf
from zarr.codecs import ZstdCodec

from modpack.datasets import sync
from modpack.datasets.action import segment_sources, segment_values
from modpack.datasets.reader import DatasetError, Episode
from modpack.recording import image_codecs


def _key(stream: str, column: str, kind: str) -> str:
    if kind in ("image", "depth") and stream.startswith("camera/"):
        return stream.replace("/", "_")
    return f"{stream.replace('/', '_')}_{column}"


def episode_table(ep: Episode, rate_hz: float, with_action: bool = True) -> dict[str, np.ndarray]:
    """Every column of an episode resampled onto one grid at `rate_hz`."""
    starts, stops = [], []
    times = {s: sync.read_times(ep, s) for s in ep.streams if ep.rows(s)}
    for t in times.values():
        starts.append(float(t[0]))
        stops.append(float(t[-1]))
    if not starts:
        raise DatasetError(f"{ep.name} holds no rows")
    ticks = sync.grid(max(starts), min(stops), rate_hz)
    if len(ticks) < 2:
        raise DatasetError(f"{ep.name}: its streams overlap for less than one tick at {rate_hz} Hz")
    table: dict[str, np.ndarray] = {"timestamp": ticks - ticks[0]}
    for stream in ep.streams:
        n = ep.rows(stream)
        if not n:
            continue
        idx = sync.hold_indices(times[stream], ticks)
        for column, kind in ep.columns(stream).items():
            if kind in ("clock", "text"):
                continue
            arr = ep.array(stream, column)
            if kind in ("image", "depth"):
                # one frame a read: zarr's orthogonal selection over a sharded array is far slower
                # (30 640x480 frames: 5.8 s against 0.2 s)
                unique, back = np.unique(idx, return_inverse=True)
                table[_key(stream, column, kind)] = np.stack([arr[int(i)] for i in unique])[back]
            else:
                table[_key(stream, column, kind)] = np.asarray(arr[:n])[idx]
    if with_action:
        cfg = OmegaConf.create(ep.attrs.get("config", "{}"))
        action = OmegaConf.select(cfg, "robot.action")
        if action:
            parts = []
            for source in segment_sources(action, ep.streams):
                t, values = segment_values(ep, source)
                parts.append(values[sync.hold_indices(t, ticks)])
            table["action"] = np.concatenate(parts, axis=1).astype(np.float32)
    return table


def export_replay_buffer(episodes: list[Episode], out: Path, rate_hz: float, image_codec: str = "jpeg",
                         image_quality: int = 95, progress: Optional[Callable[[str], None]] = None) -> dict:
    if out.exists():
        raise DatasetError(f"{out} exists already: choose another --out or remove it")
    root = zarr.open_group(str(out), mode="w-", zarr_format=3)
    data, meta = root.create_group("data"), root.create_group("meta")
    ends: list[int] = []
    arrays: dict[str, zarr.Array] = {}
    total = 0
    for ep in episodes:
        table = episode_table(ep, rate_hz)
        n = len(table["timestamp"])
        if arrays and set(table) != set(arrays):
            raise DatasetError(f"{ep.name} has other streams than the episodes before it "
                               f"(missing: {sorted(set(arrays) - set(table))}, extra: {sorted(set(table) - set(arrays))})")
        for key, values in table.items():
            if key not in arrays:
                image = values.ndim == 4 and values.dtype == np.uint8
                chunks = (1, *values.shape[1:]) if values.ndim >= 3 else (min(4096, max(1, n)), *values.shape[1:])
                arrays[key] = data.create_array(
                    key, shape=(0, *values.shape[1:]), dtype=values.dtype, chunks=chunks,
                    serializer=image_codecs.image_codec(image_codec, image_quality) if image else "auto",
                    compressors=None if image else [ZstdCodec(level=3)])
            arr = arrays[key]
            arr.resize((total + n, *arr.shape[1:]))
            arr[total:total + n] = values
        total += n
        ends.append(total)
        if progress:
            progress(ep.name)
    meta.create_array("episode_ends", data=np.asarray(ends, np.int64))
    root.attrs.update({"source": "modpack", "rate_hz": rate_hz, "episodes": [e.name for e in episodes]})
    return {"episodes": len(ends), "rows": total, "keys": sorted(arrays)}
