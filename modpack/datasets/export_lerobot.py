"""Export to a LeRobot dataset, codebase version v3.0 (what `LeRobotDataset(repo_id, root=out)` loads).

    out/meta/info.json                                  fps, totals, path templates, features
    out/meta/stats.json                                 per feature min/max/mean/std/count/q01..q99
    out/meta/tasks.parquet                              task string (index) -> task_index
    out/meta/episodes/chunk-000/file-000.parquet        one row per episode: length, where its rows
                                                        and video frames are, its own stats
    out/data/chunk-000/file-000.parquet                 every episode's rows, one after the other
    out/videos/observation.images.<camera>/chunk-000/file-000.mp4
                                                        every episode's frames in one video; an
                                                        episode is from_timestamp..to_timestamp in it

Every stream is resampled onto one clock at `--rate` (export_replay.episode_table), which
becomes the dataset's fps (LeRobot wants a whole number). Features:

- `action` (float32): robot.action, named after its segments (`left_arm.joint1`, `base.x`, ...);
- `observation.state` (float32): the follower's joint positions, group by group in robot.groups
  order, each followed by its gripper (`left_arm.joint1`, ..., `left_arm.gripper`);
- `observation.images.<camera>` (video): the RGB stream camera/<camera>, H.264 (libx264,
  else another encoder this PyAV build has), yuv420p, a keyframe every 2 frames, frame k of
  the file at k / fps s;
- LeRobot's own: `timestamp` (float32, frame_index / fps), `frame_index`, `episode_index`,
  `index` (over the whole export), `task_index` (int64); the task is the episode's
  task_description (else its task name).

Not exported: depth images (camera/<name>/depth), velocities, efforts, wrenches, the base pose,
leader arms and the head module's other fields (the replay-buffer export has them all).

Stats (stats.json, and each episode's own in the episodes parquet) are min, max, mean, std,
count and the q01..q99 quantiles LeRobot's quantile normalisation uses. Image stats are per
channel, in [0, 1], shaped (3, 1, 1), over every frame on the pixel grid LeRobot samples. One
data file and one video per camera hold the whole export: LeRobot's file size limits in
info.json only steer where its own writer starts a new file.

This follows LeRobot's published v3.0 layout (lerobot.datasets.utils, lerobot_dataset,
video_utils, compute_stats) and is tested against that layout (tests/test_export_lerobot.py),
not with lerobot, which this project does not depend on. An export was also loaded once by
hand with lerobot 0.4.4 (LeRobotDataset with the pyav and torchcodec backends, delta
timestamps, a diffusion policy's training step).
"""

from __future__ import annotations

import json
import shutil
from fractions import Fraction
from pathlib import Path
from typing import Callable, Optional

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from omegaconf import OmegaConf

from modpack.bus import keys
from modpack.datasets.export_replay import episode_table
from modpack.datasets.reader import DatasetError, Episode

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # LeRobot's defaults (max files a chunk, MB a file): written to info.json
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
VIDEO_CODECS = ("libx264", "libsvtav1", "libopenh264", "mpeg4")  # first one this PyAV build encodes
VIDEO_OPTIONS = {"libx264": {"g": "2", "crf": "23", "bf": "0"}, "libsvtav1": {"g": "2", "crf": "30"}}
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
DEFAULT_FEATURES = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"),
    ("task_index", "int64"))}
REPRESENTATION_NAMES = {"se2": ["x", "y", "yaw"], "xyz_rot6d": ["x", "y", "z", "r1", "r2", "r3", "r4", "r5", "r6"],
                        "pitch_yaw": ["pitch", "yaw"]}


def video_codec() -> str:
    for name in VIDEO_CODECS:
        if name in av.codecs_available:
            return name
    raise DatasetError(f"this PyAV build has no video encoder for LeRobot (tried {', '.join(VIDEO_CODECS)})")


# ------------------------------------------------------------------------- features
def _config(ep: Episode):
    return OmegaConf.create(ep.attrs.get("config") or "{}")


def _action_names(cfg, dim: int) -> list[str]:
    names = []
    for seg in OmegaConf.select(cfg, "robot.action") or []:
        n = int(seg.dim)
        # A segment whose source is a joint group holds that group's joint positions (cmd/<group>),
        # whatever its representation says the joints stand for: rby1m's pitch_yaw neck records
        # [head_0 (pan), head_1 (tilt)], not [pitch, yaw].
        joints = OmegaConf.select(cfg, f"robot.groups.{seg.source}.joints") if seg.representation != "gripper" else None
        parts = list(joints) if joints else REPRESENTATION_NAMES.get(str(seg.representation), [])
        if n == 1:
            names.append(str(seg.name))
        elif len(parts) == n:
            names += [f"{seg.name}.{p}" for p in parts]
        else:
            names += [f"{seg.name}.{i}" for i in range(n)]
    return names if len(names) == dim else [f"action.{i}" for i in range(dim)]


def _state_parts(ep: Episode, cfg, table: dict) -> list[tuple[str, list[str]]]:
    """(table key, names) of each part of observation.state, in order."""
    groups = list(OmegaConf.select(cfg, "robot.groups") or {})
    groups += sorted(s.split("/", 1)[1] for s in ep.streams
                     if s.count("/") == 1 and s.startswith("state/") and "position" in ep.columns(s))
    parts = []
    for group in dict.fromkeys(groups):
        stream = keys.state_stream(group).replace("/", "_")
        position, gripper = table.get(f"{stream}_position"), table.get(f"{stream}_gripper")
        if position is None:
            continue
        joints = list(OmegaConf.select(cfg, f"robot.groups.{group}.joints") or [])
        if len(joints) != position.shape[1]:
            joints = [str(i) for i in range(position.shape[1])]
        parts.append((f"{stream}_position", [f"{group}.{j}" for j in joints]))
        if gripper is not None and gripper.ndim == 2 and gripper.shape[1]:
            parts.append((f"{stream}_gripper", [f"{group}.gripper"] if gripper.shape[1] == 1 else
                          [f"{group}.gripper.{i}" for i in range(gripper.shape[1])]))
    return parts


def _cameras(ep: Episode) -> dict[str, str]:
    """Feature name -> table key of every RGB camera stream."""
    out = {}
    for stream in ep.streams:
        if stream.startswith("camera/") and ep.columns(stream).get("image") == "image":
            out[f"observation.images.{stream[len('camera/'):].replace('/', '_')}"] = stream.replace("/", "_")
    return dict(sorted(out.items()))


def _frame(ep: Episode, rate_hz: float) -> tuple[dict, dict[str, np.ndarray]]:
    """The episode's features (without video info) and its values per feature, one row a tick."""
    table = episode_table(ep, rate_hz)
    if "action" not in table:
        raise DatasetError(f"{ep.name}: its config has no robot.action, so there is no action to export")
    cfg = _config(ep)
    action = table["action"]
    dim = action.shape[1]
    features = {"action": {"dtype": "float32", "shape": [dim], "names": _action_names(cfg, dim)}}
    values = {"action": action.astype(np.float32)}
    parts = _state_parts(ep, cfg, table)
    if parts:
        names = [n for _, part in parts for n in part]
        features["observation.state"] = {"dtype": "float32", "shape": [len(names)], "names": names}
        values["observation.state"] = np.concatenate([table[k].reshape(len(action), -1) for k, _ in parts],
                                                     axis=1).astype(np.float32)
    for feature, key in _cameras(ep).items():
        frames = table[key]
        if frames.ndim != 4 or frames.shape[3] != 3 or frames.dtype != np.uint8:
            raise DatasetError(f"{ep.name}: {key} is not HxWx3 uint8 frames ({frames.dtype} {frames.shape[1:]})")
        if frames.shape[1] % 2 or frames.shape[2] % 2:
            raise DatasetError(f"{ep.name}: {key} is {frames.shape[2]}x{frames.shape[1]}: "
                               "yuv420p video needs even sizes")
        features[feature] = {"dtype": "video", "shape": list(frames.shape[1:]),
                             "names": ["height", "width", "channels"]}
        values[feature] = frames
    return features, values


# ------------------------------------------------------------------------- stats
def _vector_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    flat = x.reshape(len(x), -1)
    f = flat.astype(np.float64)
    stats = {"min": flat.min(axis=0), "max": flat.max(axis=0), "mean": f.mean(axis=0), "std": f.std(axis=0),
             "count": np.array([len(x)])}
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = np.quantile(f, q, axis=0)
    return stats


def _histogram(frames: np.ndarray) -> np.ndarray:
    """Per channel counts of each uint8 value in `frames` (N x H x W x 3): (3, 256). Every frame, on
    the pixel grid LeRobot's compute_stats samples (every k-th pixel of an image of 300 px or more,
    k = its longer side // 150)."""
    step = max(frames.shape[1:3]) // 150 if max(frames.shape[1:3]) >= 300 else 1
    hist = np.zeros((3, 256), np.int64)
    for i in range(0, len(frames), 64):
        block = frames[i:i + 64, ::step, ::step]
        for c in range(3):
            hist[c] += np.bincount(block[..., c].ravel(), minlength=256)
    return hist


def _image_stats(hist: np.ndarray, frames: int) -> dict[str, np.ndarray]:
    v = np.arange(256) / 255.0
    total = hist.sum(axis=1)
    mean = hist @ v / total
    std = np.sqrt(np.maximum(hist @ v**2 / total - mean**2, 0.0))
    seen = hist > 0
    cdf = np.cumsum(hist, axis=1)
    stats = {"min": v[seen.argmax(axis=1)], "max": v[255 - seen[:, ::-1].argmax(axis=1)], "mean": mean, "std": std}
    stats = {k: s.reshape(3, 1, 1) for k, s in stats.items()}
    stats["count"] = np.array([frames])
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = v[(cdf >= q * total[:, None]).argmax(axis=1)].reshape(3, 1, 1)
    return stats


def _lists(stats: dict[str, np.ndarray]) -> dict:
    return {k: np.asarray(v).tolist() for k, v in stats.items()}


# ------------------------------------------------------------------------- files
class _Video:
    """One camera's mp4: frames appended episode after episode, frame k at k / fps."""

    def __init__(self, path: Path, fps: int, codec: str, width: int, height: int):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.fps, self.frames = path, fps, 0
        self.container = av.open(str(path), "w")
        self.stream = self.container.add_stream(codec, rate=fps, options=VIDEO_OPTIONS.get(codec, {"g": "2"}))
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, "yuv420p"

    def add(self, frames: np.ndarray) -> None:
        for image in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts, frame.time_base = self.frames, Fraction(1, self.fps)
            self.frames += 1
            self.container.mux(self.stream.encode(frame))

    def close(self) -> None:
        if self.container is not None:
            try:
                self.container.mux(self.stream.encode(None))
            finally:
                self.container.close()
                self.container = None

    def info(self) -> dict:
        """The feature's "info", as LeRobot's get_video_info reads it from the file."""
        with av.open(str(self.path)) as c:
            s = c.streams.video[0]
            return {"video.height": s.height, "video.width": s.width, "video.codec": s.codec.canonical_name,
                    "video.pix_fmt": s.pix_fmt, "video.is_depth_map": False, "video.fps": int(s.base_rate),
                    "video.channels": 3, "has_audio": bool(c.streams.audio)}


def _column(values: np.ndarray) -> pa.Array:
    """A parquet column the way LeRobot's datasets.Features store it: scalars as values, vectors
    as fixed-size lists."""
    if values.ndim == 1:
        return pa.array(values)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet as pandas writes DataFrame({"task_index": ...}, index=tasks): LeRobot
    reads it with pandas.read_parquet, which takes the index back from the pandas metadata."""
    index = "__index_level_0__"
    pandas_meta = {
        "index_columns": [index],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": None, "field_name": index, "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), index: pa.array(tasks, pa.string())})
    pq.write_table(table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()}), path)


def _write_json(path: Path, doc: dict) -> None:
    path.write_text(json.dumps(doc, indent=4, ensure_ascii=False))


def _task(ep: Episode) -> str:
    return str(ep.attrs.get("task_description") or ep.attrs.get("task") or ep.path.parent.name)


# ------------------------------------------------------------------------- export
def export_lerobot(episodes: list[Episode], out: Path, rate_hz: float,
                   progress: Optional[Callable[[str], None]] = None) -> dict:
    out = Path(out)
    if out.exists():
        raise DatasetError(f"{out} exists already: choose another --out or remove it")
    if not episodes:
        raise DatasetError("no episodes to export")
    if abs(rate_hz - round(rate_hz)) > 1e-9 or round(rate_hz) < 1:
        raise DatasetError(f"--rate {rate_hz:g}: a LeRobot dataset needs a whole number of frames per second")
    fps = int(round(rate_hz))
    out.mkdir(parents=True)
    try:
        return _export(episodes, out, fps, progress)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise


def _export(episodes: list[Episode], out: Path, fps: int, progress) -> dict:
    features: Optional[dict] = None
    codec = None
    videos: dict[str, _Video] = {}
    data_path = out / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True)
    writer: Optional[pq.ParquetWriter] = None
    tasks: dict[str, int] = {}
    rows: list[dict] = []  # the episodes parquet, one dict per episode
    vectors: dict[str, list[np.ndarray]] = {}  # every frame's value, for the dataset's stats
    hists: dict[str, np.ndarray] = {}
    total = 0
    try:
        for ep_index, ep in enumerate(episodes):
            ep_features, values = _frame(ep, fps)
            if features is None:
                features = ep_features
                codec = video_codec() if any(f["dtype"] == "video" for f in features.values()) else None
            elif ep_features != features:
                differ = sorted(k for k in set(features) | set(ep_features) if features.get(k) != ep_features.get(k))
                raise DatasetError(f"{ep.name} has other streams than the episodes before it "
                                   f"(differ: {', '.join(differ)})")
            n = len(values["action"])
            task = _task(ep)
            tasks.setdefault(task, len(tasks))
            frame_index = np.arange(n, dtype=np.int64)
            values.update({"timestamp": (frame_index / fps).astype(np.float32), "frame_index": frame_index,
                           "episode_index": np.full(n, ep_index, np.int64),
                           "index": np.arange(total, total + n, dtype=np.int64),
                           "task_index": np.full(n, tasks[task], np.int64)})
            row = {"episode_index": ep_index, "tasks": [task], "length": n, "data/chunk_index": 0, "data/file_index": 0,
                   "dataset_from_index": total, "dataset_to_index": total + n}
            stats = {}
            for key, ft in features.items():
                if ft["dtype"] != "video":
                    continue
                if key not in videos:
                    videos[key] = _Video(out / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0), fps,
                                         codec, ft["shape"][1], ft["shape"][0])
                start = videos[key].frames
                videos[key].add(values[key])
                row.update({f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                            f"videos/{key}/from_timestamp": start / fps,
                            f"videos/{key}/to_timestamp": videos[key].frames / fps})
                hist = _histogram(values[key])
                hists[key] = hists.get(key, 0) + hist
                stats[key] = _image_stats(hist, n)
            table = pa.table({k: _column(values[k]) for k, ft in {**features, **DEFAULT_FEATURES}.items()
                              if ft["dtype"] != "video"})
            if writer is None:
                writer = pq.ParquetWriter(data_path, table.schema, compression="snappy")
            writer.write_table(table)
            for key in [*features, *DEFAULT_FEATURES]:
                if features.get(key, {}).get("dtype") != "video":
                    stats[key] = _vector_stats(values[key])
                    vectors.setdefault(key, []).append(values[key])
            row.update({f"stats/{key}/{name}": v for key in [*features, *DEFAULT_FEATURES]
                        for name, v in _lists(stats[key]).items()})
            row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            rows.append(row)
            total += n
            if progress:
                progress(ep.name)
    finally:
        if writer is not None:
            writer.close()
        for video in videos.values():
            video.close()

    for key, video in videos.items():
        features[key]["info"] = video.info()
    features = {**features, **DEFAULT_FEATURES}
    stats = {key: _lists(_vector_stats(np.concatenate(v))) for key, v in vectors.items()}
    stats.update({key: _lists(_image_stats(h, total)) for key, h in hists.items()})
    meta = out / "meta"
    (meta / "episodes/chunk-000").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), out / EPISODES_PATH, compression="snappy")
    _write_tasks(meta / "tasks.parquet", list(tasks))
    _write_json(meta / "stats.json", {key: stats[key] for key in features})
    robot = episodes[0].attrs.get("robot")
    _write_json(meta / "info.json", {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": str(robot) if robot else None,
        "total_episodes": len(rows),
        "total_frames": total,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(rows)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if videos else None,
        "features": features,
    })
    return {"episodes": len(rows), "rows": total, "keys": list(features)}
