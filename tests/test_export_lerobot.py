"""`modpack data export --format lerobot`: a dataset made with the recorder's own writers (no
processes), exported, then read back the way LeRobot's LeRobotDataset v3.0 reads it: info.json,
the episodes and tasks parquet, the data parquet, and each episode's frames from the mp4 by
from_timestamp + frame_index / fps. Checked against LeRobot's published layout, not with lerobot."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from fractions import Fraction

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from omegaconf import OmegaConf

from modpack.config.schema import RecordConfig
from modpack.bus.messages import BaseCommand, CameraFrame, DepthFrame, JointCommand, JointState
from modpack.config import compose
from modpack.datasets.export_lerobot import export_lerobot
from modpack.datasets.export_replay import episode_table
from modpack.datasets.reader import Dataset, DatasetError
from modpack.modules.head.messages import HeadTarget
from modpack.recording import layout
from modpack.recording.stream_writer import StreamWriter
from modpack.sim.camera import SyntheticCamera

SETTINGS = OmegaConf.structured(RecordConfig(image_codec="jpeg", image_quality=95))  # the `record` defaults
RATE = 15
TASK = "Pick the cloth and place it in the basket"
INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
             "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path", "features"}
DEFAULTS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64",
            "task_index": "int64"}
STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
CAMERA = "observation.images.head"


@functools.lru_cache(maxsize=1)
def _config_yaml() -> str:
    return OmegaConf.to_yaml(compose(["robot=arx5"]), resolve=True)


def _writer(ep, stream):
    return StreamWriter(ep, stream, SETTINGS, fsync=False)


def _record_episode(ds, seconds: float, phase: float, outcome="success", camera=True):
    ep = layout.create_episode(ds, layout.next_episode_name(ds), {
        "outcome": outcome, "task": "cloth", "task_description": TASK, "robot": "arx5", "config": _config_yaml()})
    t0 = 100.0 + phase
    joints = np.arange(6)
    writers = {s: _writer(ep, s) for s in ("cmd/left_arm", "cmd/right_arm", "cmd/base", "head/target",
                                           "state/left_arm", "state/right_arm", "state/neck")}
    for i in range(int(seconds * 200) + 1):  # joints, base and head at 200 Hz
        t = t0 + i / 200
        for k, group in enumerate(("left_arm", "right_arm")):
            cmd = JointCommand(position=np.sin(t + joints + k), gripper=np.array([0.04 + 0.01 * np.sin(t + k)]))
            state = JointState(position=np.cos(t + joints + k), velocity=np.zeros(6), effort=np.zeros(6),
                               gripper=np.array([0.03 + 0.01 * np.cos(t + k)]))
            for stream, msg in ((f"cmd/{group}", cmd), (f"state/{group}", state)):
                msg.seq, msg.stamp = i + 1, t
                writers[stream].add(msg, t + 0.001)
        neck = JointState(position=0.1 * np.sin(t + joints), velocity=np.zeros(6), effort=np.zeros(6),
                          gripper=np.zeros(0))
        base = BaseCommand(x=0.1 * t, y=-0.05 * t, yaw=0.01 * t)
        head = HeadTarget(action=np.linspace(0, 1, 9) + np.sin(t), representation="xyz_rot6d", segment="head",
                          position=np.zeros(6), target=np.zeros(9), position_error=0.0, rotation_error=0.0,
                          clamped=False, holding=False, pose_age=0.01)
        for stream, msg in (("state/neck", neck), ("cmd/base", base), ("head/target", head)):
            msg.seq, msg.stamp = i + 1, t
            writers[stream].add(msg, t + 0.001)
    if camera:  # 30 Hz RGB-D
        cam = SyntheticCamera(64, 48, depth=True)
        rgb, depth = _writer(ep, "camera/head"), _writer(ep, "camera/head/depth")
        for i in range(int(seconds * 30) + 1):
            t = t0 + i / 30
            f = CameraFrame(capture_stamp=t, image=cam.render(0.02 * i, 0.01 * i))
            d = DepthFrame(capture_stamp=t, depth=cam.render_depth(0.02 * i, 0.01 * i))
            f.seq = d.seq = i + 1
            rgb.add(f, t + 0.002)
            depth.add(d, t + 0.002)
        writers.update({"camera/head": rgb, "camera/head/depth": depth})
    for w in writers.values():
        w.finish()
    layout.write_commit(ep, {"episode": ep.name})
    return ep


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    ds = tmp_path_factory.mktemp("datasets") / "cloth"
    layout.open_dataset(ds, "cloth")
    _record_episode(ds, 2.5, 0.0)
    _record_episode(ds, 2.0, 7.3, outcome=None)
    return ds


@pytest.fixture(scope="module")
def exported(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "lerobot"
    episodes = Dataset(dataset).episodes()
    done = []
    result = export_lerobot(episodes, out, RATE, progress=done.append)
    assert done == [e.name for e in episodes]
    return out, episodes, result


@pytest.fixture(scope="module")
def tables(exported):
    """Each exported episode's streams on the export's clock, as export_replay resamples them."""
    return [episode_table(ep, RATE) for ep in exported[1]]


def _read(path) -> dict:
    return pq.read_table(path).to_pydict()


def _decode(path):
    """Every frame of an mp4: (times s, RGB frames)."""
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        frames = [(float(f.pts * stream.time_base), f.to_ndarray(format="rgb24")) for f in c.decode(stream)]
    return np.array([t for t, _ in frames]), np.stack([f for _, f in frames])


def test_info_json_has_every_key_and_consistent_totals(exported):
    out, episodes, result = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert set(info) == INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "arx5"
    assert info["fps"] == RATE and isinstance(info["fps"], int)
    assert info["total_episodes"] == len(episodes) == result["episodes"] == 2
    data = _read(out / info["data_path"].format(chunk_index=0, file_index=0))
    assert info["total_frames"] == len(data["index"]) == result["rows"]
    assert info["total_tasks"] == 1 and info["splits"] == {"train": "0:2"}
    assert info["chunks_size"] > 0 and info["data_files_size_in_mb"] > 0 and info["video_files_size_in_mb"] > 0
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    ft = info["features"]
    assert result["keys"] == list(ft)
    assert set(ft) == {"action", "observation.state", CAMERA, *DEFAULTS}  # no depth video
    for key, dtype in DEFAULTS.items():
        assert ft[key] == {"dtype": dtype, "shape": [1], "names": None}
    assert ft["action"]["dtype"] == "float32" and ft["action"]["shape"] == [26]
    assert ft["action"]["names"][:4] == ["base.x", "base.y", "base.yaw", "head.x"]
    assert "left_arm.joint1" in ft["action"]["names"] and "right_gripper" in ft["action"]["names"]
    state = ft["observation.state"]
    assert state["dtype"] == "float32" and state["shape"] == [20] and len(state["names"]) == 20
    assert state["names"][:7] == [f"left_arm.joint{i}" for i in range(1, 7)] + ["left_arm.gripper"]
    assert state["names"][-6:] == [f"neck.joint{i}" for i in range(1, 7)]
    cam = ft[CAMERA]
    assert cam["dtype"] == "video" and cam["shape"] == [48, 64, 3] and cam["names"] == ["height", "width", "channels"]
    assert cam["info"] == {"video.height": 48, "video.width": 64, "video.codec": cam["info"]["video.codec"],
                           "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": RATE,
                           "video.channels": 3, "has_audio": False}
    assert cam["info"]["video.codec"] in ("h264", "av1", "mpeg4")
    assert all("/" not in key for key in ft)  # LeRobot refuses feature names with '/'


def test_data_parquet_rows_indices_and_timestamps(exported):
    out, episodes, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    non_video = [k for k, f in info["features"].items() if f["dtype"] != "video"]
    assert table.column_names == non_video
    for key in non_video:
        ft, typ = info["features"][key], table.schema.field(key).type
        if ft["shape"] == [1]:
            assert typ == pa.from_numpy_dtype(np.dtype(ft["dtype"])), key
        else:  # datasets.Sequence(length=n): a fixed-size list
            assert pa.types.is_fixed_size_list(typ) and typ.list_size == ft["shape"][0], key
            assert typ.value_type == pa.float32(), key
    data = table.to_pydict()
    n = info["total_frames"]
    np.testing.assert_array_equal(data["index"], np.arange(n))
    eps = _read(out / "meta/episodes/chunk-000/file-000.parquet")
    for e in range(2):
        lo, hi = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        np.testing.assert_array_equal(data["episode_index"][lo:hi], np.full(hi - lo, e))
        np.testing.assert_array_equal(data["frame_index"][lo:hi], np.arange(hi - lo))
        ts = np.asarray(data["timestamp"][lo:hi], np.float32)
        np.testing.assert_array_equal(ts, (np.arange(hi - lo) / RATE).astype(np.float32))
    assert set(data["task_index"]) == {0}


def test_episodes_and_tasks_parquet_point_into_the_files(exported):
    out, episodes, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    eps = _read(out / "meta/episodes/chunk-000/file-000.parquet")
    assert eps["episode_index"] == [0, 1] and eps["tasks"] == [[TASK], [TASK]]
    assert eps["dataset_from_index"][0] == 0 and eps["dataset_to_index"][-1] == info["total_frames"]
    assert eps["dataset_to_index"][0] == eps["dataset_from_index"][1]
    assert sum(eps["length"]) == info["total_frames"]
    for e in range(2):
        assert eps["dataset_to_index"][e] - eps["dataset_from_index"][e] == eps["length"][e]
        assert abs(eps["length"][e] - [2.5, 2.0][e] * RATE) <= 1
        for key in ("data/chunk_index", "data/file_index", "meta/episodes/chunk_index", "meta/episodes/file_index",
                    f"videos/{CAMERA}/chunk_index", f"videos/{CAMERA}/file_index"):
            assert eps[key][e] == 0, key
        assert eps[f"videos/{CAMERA}/from_timestamp"][e] == pytest.approx(eps["dataset_from_index"][e] / RATE)
        assert eps[f"videos/{CAMERA}/to_timestamp"][e] == pytest.approx(eps["dataset_to_index"][e] / RATE)
        # the files LeRobotDatasetMetadata.get_data_file_path / get_video_file_path name
        data_file = info["data_path"].format(chunk_index=eps["data/chunk_index"][e],
                                             file_index=eps["data/file_index"][e])
        video_file = info["video_path"].format(video_key=CAMERA, chunk_index=eps[f"videos/{CAMERA}/chunk_index"][e],
                                               file_index=eps[f"videos/{CAMERA}/file_index"][e])
        for path in (data_file, video_file):
            assert (out / path).is_file(), path
    for key, ft in info["features"].items():  # each episode's own stats, as LeRobot keeps them
        for stat in STATS:
            value = np.asarray(eps[f"stats/{key}/{stat}"][0])
            shape = (1,) if stat == "count" else (3, 1, 1) if ft["dtype"] == "video" else tuple(ft["shape"])
            assert value.shape == shape, (key, stat)
        assert eps[f"stats/{key}/count"] == [[eps["length"][0]], [eps["length"][1]]]
    # tasks: the task string is the (pandas) index, task_index a column
    tasks = pq.read_table(out / "meta/tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    assert tasks.to_pydict() == {"task_index": [0], "__index_level_0__": [TASK]}
    try:
        import pandas as pd
    except ImportError:
        return
    df = pd.read_parquet(out / "meta/tasks.parquet")
    assert list(df.index) == [TASK] and int(df.loc[TASK].task_index) == 0 and df.iloc[0].name == TASK


def test_video_frames_sit_at_their_timestamps_and_match_the_source(exported, tables):
    out, episodes, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    eps = _read(out / "meta/episodes/chunk-000/file-000.parquet")
    times, frames = _decode(out / info["video_path"].format(video_key=CAMERA, chunk_index=0, file_index=0))
    assert len(frames) == info["total_frames"]
    np.testing.assert_allclose(times, np.arange(len(frames)) / RATE, atol=1e-6)
    with av.open(str(out / f"videos/{CAMERA}/chunk-000/file-000.mp4")) as c:
        s = c.streams.video[0]
        assert float(s.duration * s.time_base) == pytest.approx(eps[f"videos/{CAMERA}/to_timestamp"][-1])
        assert Fraction(s.average_rate) == RATE
    for e, ep in enumerate(episodes):
        lo, hi = eps[f"videos/{CAMERA}/from_timestamp"][e], eps[f"videos/{CAMERA}/to_timestamp"][e]
        inside = (times >= lo - 1e-4) & (times < hi - 1e-4)
        assert inside.sum() == eps["length"][e]
        # what LeRobotDataset asks for: from_timestamp + timestamp, within tolerance_s = 1e-4
        query = lo + np.arange(eps["length"][e]) / RATE
        assert np.abs(times[inside] - query).max() < 1e-4
        source = tables[e]["camera_head"]
        err = np.abs(frames[inside].astype(float) - source.astype(float)).mean()
        assert err < 12, f"{ep.name}: mean abs error {err:.1f}"


def test_stats_json_covers_every_feature(exported, tables):
    out, _, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    stats = json.loads((out / "meta/stats.json").read_text())
    data = _read(out / "data/chunk-000/file-000.parquet")
    assert set(stats) == set(info["features"])
    n = info["total_frames"]
    for key, ft in info["features"].items():
        assert set(stats[key]) == STATS, key
        assert stats[key]["count"] == [n], key
        shape = (3, 1, 1) if ft["dtype"] == "video" else tuple(ft["shape"])
        for stat in STATS - {"count"}:
            assert np.asarray(stats[key][stat]).shape == shape, (key, stat)
        lo, hi, mean = (np.asarray(stats[key][s], float) for s in ("min", "max", "mean"))
        assert np.all(lo <= mean + 1e-9) and np.all(mean <= hi + 1e-9), key
        if ft["dtype"] == "video":  # per channel, in [0, 1], over the source frames
            pixels = np.concatenate([t["camera_head"] for t in tables]).reshape(-1, 3) / 255.0
            np.testing.assert_allclose(mean.reshape(3), pixels.mean(0), atol=1e-9)
            np.testing.assert_allclose(np.asarray(stats[key]["std"]).reshape(3), pixels.std(0), atol=1e-9)
            np.testing.assert_allclose(lo.reshape(3), pixels.min(0))
            np.testing.assert_allclose(hi.reshape(3), pixels.max(0))
            np.testing.assert_allclose(np.asarray(stats[key]["q50"]).reshape(3), np.quantile(pixels, 0.5, axis=0,
                                       method="inverted_cdf"))
        else:
            values = np.asarray(data[key], float).reshape(n, -1)
            np.testing.assert_allclose(lo.reshape(-1), values.min(0), rtol=1e-6)
            np.testing.assert_allclose(hi.reshape(-1), values.max(0), rtol=1e-6)
            np.testing.assert_allclose(mean.reshape(-1), values.mean(0), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(np.asarray(stats[key]["std"]).reshape(-1), values.std(0), rtol=1e-4, atol=1e-6)


def test_action_and_state_are_the_resampled_streams(exported, tables):
    out, episodes, _ = exported
    data = _read(out / "data/chunk-000/file-000.parquet")
    eps = _read(out / "meta/episodes/chunk-000/file-000.parquet")
    for e, table in enumerate(tables):
        lo, hi = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        np.testing.assert_array_equal(np.asarray(data["action"][lo:hi], np.float32), table["action"])
        state = np.concatenate([table["state_left_arm_position"], table["state_left_arm_gripper"],
                                table["state_right_arm_position"], table["state_right_arm_gripper"],
                                table["state_neck_position"]], axis=1).astype(np.float32)
        np.testing.assert_array_equal(np.asarray(data["observation.state"][lo:hi], np.float32), state)


def test_bad_input_is_one_line_and_leaves_nothing(dataset, exported, tmp_path):
    out, episodes, _ = exported
    with pytest.raises(DatasetError, match="exists already"):
        export_lerobot(episodes, out, RATE)
    with pytest.raises(DatasetError, match="whole number"):
        export_lerobot(episodes, tmp_path / "a", 7.5)
    assert not (tmp_path / "a").exists()
    other = tmp_path / "other"
    layout.open_dataset(other, "cloth")
    no_camera = Dataset(other).episode(_record_episode(other, 1.0, 0.0, camera=False).name)
    with pytest.raises(DatasetError, match="other streams") as err:
        export_lerobot([no_camera, *episodes], tmp_path / "b", RATE)
    assert "\n" not in str(err.value) and CAMERA in str(err.value)
    assert not (tmp_path / "b").exists()


def test_cli_exports_lerobot(dataset, tmp_path):
    out = tmp_path / "cli"
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "data", "export", str(dataset), "--format",
                           "lerobot", "--out", str(out), "--include", "success,unlabelled"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    info = json.loads((out / "meta/info.json").read_text())
    assert info["total_episodes"] == 2 and info["fps"] == 10  # the task's obs_rate_hz
    assert "2 episodes" in proc.stdout
