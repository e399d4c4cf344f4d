"""The robot's action vector (robot.action: base, head, arms, grippers) from recorded streams.

Each segment comes from the command stream that drove it: `base` from cmd/base (x, y, yaw), a
joint group from cmd/<group>.position, `<group>.gripper` from cmd/<group>.gripper, and the
head pose from head/target.action (what the head module commanded, in the segment's own
representation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modpack.bus import keys
from modpack.datasets import sync
from modpack.datasets.reader import DatasetError, Episode

HEAD_TARGET = "head/target"


@dataclass(frozen=True)
class SegmentSource:
    name: str
    stream: str
    columns: tuple[str, ...]
    dim: int


def segment_sources(action_cfg, streams: list[str] | None) -> list[SegmentSource]:
    """Where each action segment comes from; DatasetError names a segment nothing recorded
    (`streams`: an episode's streams; None: where a full recording would have it)."""
    out = []
    for seg in action_cfg:
        src, dim = str(seg.source), int(seg.dim)
        if src == "base":
            found = SegmentSource(seg.name, keys.BASE_COMMAND, ("x", "y", "yaw"), dim)
        elif src == "head_pose" or (streams is not None and HEAD_TARGET in streams and seg.representation == "xyz_rot6d"
                                    and keys.command_stream(src) not in streams):
            found = SegmentSource(seg.name, HEAD_TARGET, ("action",), dim)
        elif src.endswith(".gripper"):
            found = SegmentSource(seg.name, keys.command_stream(src[: -len(".gripper")]), ("gripper",), dim)
        else:
            found = SegmentSource(seg.name, keys.command_stream(src), ("position",), dim)
        if streams is not None and found.stream not in streams:
            raise DatasetError(f"action segment '{seg.name}' comes from {found.stream}, which this episode did not record")
        out.append(found)
    return out


def segment_values(ep: Episode, source: SegmentSource) -> tuple[np.ndarray, np.ndarray]:
    """(times on the common clock, values N x dim) of one segment."""
    data = ep.read(source.stream, ["t", "recv", *source.columns])
    parts = [np.asarray(data[c], float).reshape(len(data["recv"]), -1) for c in source.columns]
    values = np.concatenate(parts, axis=1)
    if values.shape[1] != source.dim:
        raise DatasetError(f"{ep.name}: action segment '{source.name}' has {values.shape[1]} values in "
                           f"{source.stream}, robot.action says {source.dim}")
    return sync.stream_times(data["t"], data["recv"]), values
