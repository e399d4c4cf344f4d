"""Training samples from recorded episodes: every stream synchronised to the head camera.

The clock of a sample is the head camera (the first camera mounted on the neck), its frames
downsampled to `task.obs_rate_hz`: each anchor is a real head-camera capture stamp. At an
anchor the policy observes what the robot measured at or before it (`interpolate.preceding`:
the frames of the task's cameras, the joint and gripper states, the joint-effort history);
nothing captured after the anchor. The actions are what the operator commanded (`cmd/*` and
the head module's `head/target`), interpolated by their representation (linear, SLERP for
orientations) at the anchor and every 1 / obs_rate_hz after it: the times deploy plays a
chunk's rows at. The base action is relative to the base's measured pose at the
observation's anchor (or, with `policy.base_anchor=command`, to the base target last
commanded at it), everything else absolute.

A sample i holds the observations of anchors i-n_obs+1 .. i (padded with the first anchor
at the episode's start) and the chunk of anchor i, `policy.horizon` rows (past the episode's
last anchor its last command holds). Samples lie where every stream has samples: from the
latest first sample to the earliest last one.
Nothing here imports torch: deploy builds its observations with the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from modpack.bus import keys
from modpack.datasets import interpolate, sync
from modpack.datasets.action import SegmentSource, segment_sources
from modpack.datasets.reader import DatasetError, Episode
from modpack.robots.odometry_jump import OdometryJumps


@dataclass(frozen=True)
class ImageInput:
    """One image the policy sees: a camera's RGB, or its depth (repeated over three channels)."""
    camera: str
    kind: str  # "rgb" or "depth"

    @property
    def stream(self) -> str:
        return keys.camera_stream(self.camera) if self.kind == "rgb" else keys.depth_stream(self.camera)

    @property
    def column(self) -> str:
        return "image" if self.kind == "rgb" else "depth"

    @property
    def name(self) -> str:
        return self.camera if self.kind == "rgb" else f"{self.camera}_depth"


@dataclass(frozen=True)
class ActionSegment(SegmentSource):
    """Where an action segment comes from, and how it is interpolated and referenced."""
    representation: str
    relative_to_base: bool  # the base action: relative to the base pose at the observation


@dataclass(frozen=True)
class ObservationSpec:
    """What a policy observes and predicts, from the robot, the task and the policy config."""
    anchor: str  # the camera whose capture stamps are the samples' clock
    rate_hz: float
    images: tuple[ImageInput, ...]
    proprio: tuple[tuple[str, str], ...]  # (stream, column) of each joint/gripper state, in order
    torque: tuple[str, ...]  # state streams whose `effort` history is observed (task.use_torque)
    torque_history: int
    torque_rate_hz: float
    actions: tuple[ActionSegment, ...]
    n_obs_steps: int
    horizon: int
    base_anchor: str = "state"  # policy.base_anchor: the base action relative to the measured pose or the commanded one
    # m/s, rad/s: a recorded base pose faster than this from the one before is an odometry jump
    # (a relocalisation), which no sample may span (twice robot.base's limits; None: no base)
    base_jump_speeds: tuple[float, float] | None = None

    @property
    def action_dim(self) -> int:
        return sum(s.dim for s in self.actions)

    def layout(self) -> list[dict]:
        """The action layout a checkpoint is tied to (deploy refuses another)."""
        return [{"name": s.name, "dim": s.dim, "representation": s.representation} for s in self.actions]


def head_camera(robot_cfg) -> str:
    cameras = dict(robot_cfg.cameras or {})
    if not cameras:
        raise DatasetError(f"robot {robot_cfg.name} has no camera: a policy needs the head camera's clock")
    for name, cam in cameras.items():
        if str(cam.get("mount", "")) == "neck":
            return name
    return next(iter(cameras))


def observation_spec(cfg) -> ObservationSpec:
    """The spec of `cfg.robot`, `cfg.task` and `cfg.policy`; DatasetError names a bad field."""
    robot, task, policy = cfg.robot, cfg.task, cfg.policy
    if task is None or policy is None:
        raise DatasetError("a policy needs a task (task=cloth or task=box) and a policy config")
    cameras = dict(robot.cameras or {})
    images = []
    for name in task.cameras:
        if name not in cameras:
            raise DatasetError(f"task.cameras names '{name}', which robot {robot.name} does not have "
                               f"(it has: {', '.join(cameras) or 'none'})")
        images.append(ImageInput(name, "rgb"))
        if policy.use_depth and cameras[name].get("depth"):
            images.append(ImageInput(name, "depth"))
    if not images:
        raise DatasetError("task.cameras is empty: the policy needs at least one camera")
    proprio = []
    for group, gcfg in robot.groups.items():
        proprio.append((keys.state_stream(group), "position"))
        if gcfg.get("gripper") is not None:
            proprio.append((keys.state_stream(group), "gripper"))
    arms = [str(seg.source) for seg in robot.action if seg.representation == "joints"]
    actions = []
    for seg, src in zip(robot.action, segment_sources(robot.action, streams=None)):
        actions.append(ActionSegment(str(seg.name), src.stream, src.columns, int(seg.dim), str(seg.representation),
                                     relative_to_base=str(seg.source) == "base"))
    torque = tuple(keys.state_stream(a) for a in arms) if task.use_torque else ()
    if len({len(robot.groups[a].joints) for a in arms if task.use_torque}) > 1:
        raise DatasetError(f"task.use_torque: the arms of {robot.name} have different joint counts "
                           f"({', '.join(f'{a} {len(robot.groups[a].joints)}' for a in arms)}); one torque input needs equal arms")
    return ObservationSpec(
        anchor=head_camera(robot), rate_hz=float(task.obs_rate_hz), images=tuple(images), proprio=tuple(proprio),
        torque=torque, torque_history=int(policy.torque_history), torque_rate_hz=float(policy.torque_rate_hz),
        actions=tuple(actions), n_obs_steps=int(policy.n_obs_steps), horizon=int(policy.horizon),
        base_anchor=str(policy.get("base_anchor", "state")),
        base_jump_speeds=None if robot.base is None else (2 * float(robot.base.max_linear_velocity),
                                                          2 * float(robot.base.max_angular_velocity)))


# -- one episode --------------------------------------------------------------------------
def anchor_times(frame_times: np.ndarray, rate_hz: float, start: float) -> np.ndarray:
    """Head-camera capture stamps downsampled to `rate_hz`: for each tick of a grid from the
    first frame at or after `start`, the latest frame at or before the tick."""
    frames = np.asarray(frame_times, float)
    frames = frames[frames >= start]
    if len(frames) < 1:
        return frames
    ticks = sync.grid(frames[0], frames[-1], rate_hz)
    return np.unique(frames[sync.hold_indices(frames, ticks)])


@dataclass
class EpisodeSamples:
    """An episode's synchronised arrays (low-dimensional ones in memory, frames as indices)."""
    name: str
    anchors: np.ndarray  # N, s on the common clock
    frames: dict[str, np.ndarray]  # ImageInput.name -> N frame indices into its stream
    proprio: np.ndarray  # N x P
    torque: np.ndarray  # N x arms x torque_history x joints (empty when not observed)
    base_pose: np.ndarray  # N x 3, the base pose (x, y, yaw) at each anchor its base action is relative to
    actions: np.ndarray  # N x horizon x action_dim, float32: anchor i's chunk, at anchor i + k / rate_hz; the base segment absolute
    base_slice: slice | None = None  # where the base segment sits in an action
    usable: np.ndarray | None = None  # N bools: the samples training takes (False: it spans an odometry jump); None: all
    jumps: int = 0  # odometry jumps in the episode's base states

    def usable_indices(self) -> np.ndarray:
        """The anchors a training sample may be drawn at."""
        return np.arange(len(self.anchors)) if self.usable is None else np.flatnonzero(self.usable)

    def __len__(self) -> int:
        return len(self.anchors)

    def sample(self, i: int, n_obs: int, horizon: int) -> dict[str, np.ndarray]:
        """Sample i: observation rows (history, padded with row 0) and the action chunk, the
        base segment made relative to the base pose at anchor i."""
        n = len(self.anchors)
        obs_rows = observation_rows(n, i, n_obs)
        if horizon > self.actions.shape[1]:
            raise ValueError(f"a chunk of {horizon} rows was asked of samples built with {self.actions.shape[1]}")
        actions = self.actions[i, :horizon].astype(np.float64)  # (a copy)
        if self.base_slice is not None:
            actions[:, self.base_slice] = interpolate.relative_se2(actions[:, self.base_slice], self.base_pose[i])
        return {"obs_rows": obs_rows, "proprio": self.proprio[obs_rows], "torque": self.torque[obs_rows],
                "frames": {k: v[obs_rows] for k, v in self.frames.items()}, "action": actions.astype(np.float32)}


@dataclass
class Observed:
    """What the policy observes at each anchor (the arrays of EpisodeSamples, without actions)."""
    frames: dict[str, np.ndarray]  # ImageInput.name -> N frame indices into its stream
    proprio: np.ndarray  # N x P, float32
    torque: np.ndarray  # N x arms x torque_history x joints (empty when not observed)
    base_pose: np.ndarray  # N x 3, the base action's reference at each anchor: measured, or commanded (zeros without a base action)


def observes_base(spec: ObservationSpec) -> bool:
    return any(s.relative_to_base for s in spec.actions)


def observe(spec: ObservationSpec, clocks: dict[str, np.ndarray], read: Callable[[str, str], np.ndarray],
            anchors: np.ndarray) -> Observed:
    """The observation at each anchor from every observed stream's samples: `clocks[stream]`
    (times on the common clock, increasing) and `read(stream, column)` (their values, one row
    per sample). Only samples at or before an anchor are used (`interpolate.preceding`). A
    recorded episode and deploy's live buffers both come through here."""
    anchors = np.asarray(anchors, float)
    frames = {i.name: sync.hold_indices(clocks[i.stream], anchors) for i in spec.images}
    proprio_parts = []
    for stream, column in spec.proprio:
        values = read(stream, column).reshape(len(clocks[stream]), -1)
        proprio_parts.append(interpolate.preceding(clocks[stream], values, anchors))
    proprio = np.concatenate(proprio_parts, axis=1).astype(np.float32)

    if spec.torque:
        offsets = -np.arange(spec.torque_history - 1, -1, -1) / spec.torque_rate_hz  # oldest first
        query = (anchors[:, None] + offsets[None, :]).reshape(-1)
        arms = []
        for stream in spec.torque:
            effort = read(stream, "effort").reshape(len(clocks[stream]), -1)
            arms.append(interpolate.preceding(clocks[stream], effort, query).reshape(len(anchors), spec.torque_history, -1))
        torque = np.stack(arms, axis=1).astype(np.float32)
    else:
        torque = np.zeros((len(anchors), 0, 0, 0), np.float32)

    if observes_base(spec):
        pose = read(keys.BASE_STATE, "pose").reshape(len(clocks[keys.BASE_STATE]), -1)[:, :3]
        base_pose = interpolate.preceding(clocks[keys.BASE_STATE], pose, anchors)
        if spec.base_anchor == "command":
            base_pose = commanded_base(clocks.get(keys.BASE_COMMAND), read, anchors, base_pose)
    else:
        base_pose = np.zeros((len(anchors), 3))
    return Observed(frames, proprio, torque, base_pose)


def commanded_base(times: np.ndarray | None, read: Callable[[str, str], np.ndarray], anchors: np.ndarray,
                   measured: np.ndarray) -> np.ndarray:
    """The base target (x, y, yaw) last commanded at or before each anchor (cmd/base), and the
    measured pose at an anchor before the first command (a deploy's first chunk: nothing has
    been commanded yet, and the robot stands where it was measured)."""
    out = np.array(measured, float)
    if times is None or not len(times):
        return out
    commanded = np.stack([read(keys.BASE_COMMAND, c).reshape(-1) for c in ("x", "y", "yaw")], axis=1)
    keep = sync.increasing_mask(times)  # (a clock that went back: those rows are passed over)
    times, commanded = np.asarray(times, float)[keep], commanded[keep]
    idx = np.searchsorted(times, np.asarray(anchors, float), side="right") - 1
    known = idx >= 0
    out[known] = commanded[idx[known]]
    return out


def observation_rows(n_anchors: int, i: int, n_obs: int) -> np.ndarray:
    """Rows of the observation history of anchor i: i-n_obs+1 .. i, padded with row 0."""
    return np.clip(np.arange(i - n_obs + 1, i + 1), 0, n_anchors - 1)


def live_anchors(frame_times: np.ndarray, rate_hz: float, n_obs: int) -> np.ndarray:
    """Deploy's anchors: the newest head-camera frame and the n_obs-1 before it on a grid of
    `rate_hz` going back from it (each the latest frame at or before its tick, as
    `anchor_times` picks them), padded with the oldest, so the history has training's spacing."""
    frames = np.asarray(frame_times, float)
    ticks = frames[-1] - np.arange(n_obs - 1, -1, -1) / rate_hz
    return frames[sync.hold_indices(frames, ticks)]


def _require(ep: Episode, stream: str, what: str) -> None:
    if stream not in ep.streams or not ep.rows(stream):
        raise DatasetError(f"{ep.name}: {what} needs {stream}, which this episode did not record "
                           f"(it has: {', '.join(ep.streams)})")


def observed_span(clocks: dict[str, np.ndarray], streams) -> tuple[float, float]:
    """(start, stop) s on the common clock in which every one of `streams` has samples: an
    observation exists only from the moment each observed stream has one, and past a stream's
    last sample every anchor would repeat it, as if the robot had frozen or the operator had
    let go (a writer that died, a stream cut short)."""
    return max(float(clocks[s][0]) for s in streams), min(float(np.max(clocks[s])) for s in streams)


def episode_samples(ep: Episode, spec: ObservationSpec) -> EpisodeSamples:
    """Synchronise one recorded episode to the spec's anchors."""
    anchor_stream = keys.camera_stream(spec.anchor)
    _require(ep, anchor_stream, f"the head camera ({spec.anchor}, the samples' clock)")
    for image in spec.images:
        _require(ep, image.stream, f"the image input {image.name}")
    for stream, _ in spec.proprio:
        _require(ep, stream, "the proprioception")
    for stream in spec.torque:
        _require(ep, stream, "the torque input (task.use_torque)")
    for seg in spec.actions:
        _require(ep, seg.stream, f"the action segment {seg.name}")
    base = observes_base(spec)
    if base:
        _require(ep, keys.BASE_STATE, "the relative base action")

    observed = {s for s, _ in spec.proprio} | {i.stream for i in spec.images} | set(spec.torque)
    if base:
        observed.add(keys.BASE_STATE)
    clocks = {s: sync.read_times(ep, s) for s in observed | {anchor_stream} | {a.stream for a in spec.actions}}
    start, stop = observed_span(clocks, observed | {a.stream for a in spec.actions})
    anchors = anchor_times(clocks[anchor_stream], spec.rate_hz, start)
    anchors = anchors[anchors <= stop]
    if len(anchors) < 2:
        raise DatasetError(f"{ep.name}: fewer than two head-camera frames (at {spec.rate_hz:g} Hz) while every "
                           f"stream has samples ({start:.2f} to {stop:.2f} s)")

    cache: dict[tuple[str, str], np.ndarray] = {}

    def read(stream: str, column: str) -> np.ndarray:
        if (stream, column) not in cache:
            cache[(stream, column)] = np.asarray(ep.read(stream, [column])[column], float)
        return cache[(stream, column)]

    seen = observe(spec, clocks, read, anchors)
    frames, proprio, torque, base_pose = seen.frames, seen.proprio, seen.torque, seen.base_pose

    # Each anchor's chunk is the commands at anchor + k / rate_hz, the times deploy plays its rows
    # at (a chunk's row k at t_obs + k dt): not at the next anchors, which a stall of the head
    # camera spaces wider (a 0.5 s gap of frames would teach a motion five times too fast).
    # Past the episode's last anchor the last command holds.
    times = np.minimum(chunk_times(anchors, spec.rate_hz, spec.horizon), anchors[-1]).reshape(-1)
    parts, base_slice, at = [], None, 0
    for seg in spec.actions:
        values = np.concatenate([read(seg.stream, c).reshape(len(clocks[seg.stream]), -1) for c in seg.columns], axis=1)
        if values.shape[1] != seg.dim:
            raise DatasetError(f"{ep.name}: action segment '{seg.name}' has {values.shape[1]} values in "
                               f"{seg.stream}, robot.action says {seg.dim}")
        parts.append(interpolate.interpolate(seg.representation, clocks[seg.stream], values, times))
        if seg.relative_to_base:
            base_slice = slice(at, at + seg.dim)
        at += seg.dim
    # float32 (a chunk a sample, horizon times the rows: 120 s at 10 Hz, 16 rows, 26 values is 2 MB)
    actions = np.concatenate(parts, axis=1).reshape(len(anchors), spec.horizon, at).astype(np.float32)
    for what, values in (("proprioception", proprio), ("torque input", torque), ("base pose", base_pose),
                         ("actions", actions)):
        if not np.all(np.isfinite(values)):
            # a row stored as NaN (a field that changed shape: the stream's health counts
            # shape_changes) would make the normaliser, and every loss after it, NaN
            raise DatasetError(f"{ep.name}: its {what} holds values that are not finite (see its streams' "
                               f"shape_changes in modpack data check); modpack data label {ep.name} discard "
                               f"trains without it")
    usable, jumps = None, 0
    if base and spec.base_jump_speeds is not None:
        jump_times = odometry_jump_times(clocks[keys.BASE_STATE], read(keys.BASE_STATE, "pose"), spec.base_jump_speeds)
        jumps = len(jump_times)
        if jumps:
            usable = spans_no_jump(anchors, spec.n_obs_steps, spec.horizon, spec.rate_hz, jump_times)
    return EpisodeSamples(ep.name, anchors, frames, proprio, torque, base_pose, actions, base_slice, usable, jumps)


def odometry_jump_times(times: np.ndarray, poses: np.ndarray, speeds: tuple[float, float]) -> np.ndarray:
    """The times of the base states that jumped from the one before (robots/odometry_jump.py)."""
    jumps = OdometryJumps(*speeds)
    poses = np.asarray(poses, float).reshape(len(times), -1)[:, :3]
    return np.asarray([t for t, pose in zip(times, poses) if jumps.jumped(pose, float(t))], float)


def spans_no_jump(anchors: np.ndarray, n_obs: int, horizon: int, rate_hz: float, jump_times: np.ndarray) -> np.ndarray:
    """Per anchor: True unless a jump falls after its oldest observation row and no later than
    its chunk's last row. Across a relocalisation the base pose the chunk is made relative to
    and the commanded targets are in different odometry frames (the base module re-references
    at the jump): a label that walks the robot by the jump."""
    anchors = np.asarray(anchors, float)
    n = len(anchors)
    first = anchors[np.clip(np.arange(n) - n_obs + 1, 0, n - 1)]
    last = anchors + (horizon - 1) / float(rate_hz)
    jumps = np.sort(np.asarray(jump_times, float))
    # the number of jumps at or before `last` less those at or before `first`: the jumps in (first, last]
    return np.searchsorted(jumps, last, side="right") - np.searchsorted(jumps, first, side="right") == 0


def chunk_times(anchors: np.ndarray, rate_hz: float, horizon: int) -> np.ndarray:
    """N x horizon: the times of each anchor's chunk rows, one 1 / rate_hz apart from it."""
    return np.asarray(anchors, float)[:, None] + np.arange(horizon)[None, :] / float(rate_hz)
