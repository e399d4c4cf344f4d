"""The recorder's storage, without processes: rows in, the same rows out; a crash's leftovers
recovered; a damaged chunk named by `check`; images within their codec's error."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr
from omegaconf import OmegaConf

from modpack.config.schema import RecordConfig
from modpack.bus.messages import CameraFrame, DepthFrame, JointState
from modpack.datasets.check import check_episode
from modpack.datasets.reader import Dataset
from modpack.modules.head.messages import HeadTarget
from modpack.recording import layout, recovery
from modpack.recording.stream_writer import StreamWriter

SETTINGS = OmegaConf.structured(RecordConfig(image_codec="jpeg", image_quality=95))  # the `record` defaults


def _episode(tmp_path):
    ds = tmp_path / "cloth"
    layout.open_dataset(ds, "cloth")
    return ds, layout.create_episode(ds, layout.next_episode_name(ds), {"outcome": None, "config": "{}"})


def _joint(i: int, dof: int = 6) -> JointState:
    m = JointState(position=np.full(dof, 0.01 * i), velocity=np.arange(dof) * 1.0 + i, effort=-np.ones(dof) * i,
                   gripper=np.array([0.001 * i]))
    m.seq, m.stamp = i + 1, 1000.0 + i * 0.002
    return m


def test_rows_written_in_blocks_read_back_exactly(tmp_path):
    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", SETTINGS, fsync=True)
    sent = [_joint(i) for i in range(1234)]
    for k, m in enumerate(sent):
        w.add(m, 2000.0 + k * 0.002)
        if k % 500 == 499:
            assert w.flush() == 500
    w.finish()
    data = layout.read_stream(layout.stream_groups(ep)["state/left_arm"])
    assert len(data["t"]) == 1234
    np.testing.assert_array_equal(data["seq"], np.arange(1, 1235))
    np.testing.assert_allclose(data["t"], [m.stamp for m in sent])
    np.testing.assert_allclose(data["recv"], 2000.0 + np.arange(1234) * 0.002)
    np.testing.assert_array_equal(data["position"], np.stack([m.position for m in sent]))
    np.testing.assert_array_equal(data["effort"], np.stack([m.effort for m in sent]))
    np.testing.assert_array_equal(data["gripper"][:, 0], [m.gripper[0] for m in sent])
    # blocks, not rows: one chunk holds about a flush of rows, and a shard many chunks
    arr = layout.stream_arrays(layout.stream_groups(ep)["state/left_arm"])["position"]
    assert arr.chunks[0] >= 256 and arr.shards[0] >= 4 * arr.chunks[0]


def test_each_write_is_made_durable_and_a_failed_sync_is_a_write_error(tmp_path, monkeypatch):
    """fsync=True: every block written is synced to disk (one syncfs of the episode's
    filesystem) before the stream's `rows` names it, and `rows` is synced before the next
    block; a sync that fails (EIO) is the stream's write error."""
    import errno

    from modpack.recording.stream_writer import StreamWriteError

    _, ep = _episode(tmp_path)
    meta = layout.stream_path(ep, "state/left_arm") / "zarr.json"
    rows_at_sync = []  # the stream's `rows` as the file held it at each sync
    monkeypatch.setattr(layout, "_SYNCFS",
                        lambda fd: rows_at_sync.append(json.loads(meta.read_text())["attributes"]["rows"]) or 0)
    w = StreamWriter(ep, "state/left_arm", SETTINGS, fsync=True)
    for k in range(300):
        w.add(_joint(k), 2000.0 + k * 0.002)
    w.flush()
    assert rows_at_sync == [0, 300]  # the block first, then `rows`

    def broken(fd):
        import ctypes

        ctypes.set_errno(errno.EIO)
        return -1

    monkeypatch.setattr(layout, "_SYNCFS", broken)
    w.add(_joint(300), 2000.6)
    with pytest.raises(StreamWriteError, match="Input/output error"):
        w.flush()


def test_gaps_and_shape_changes_are_counted(tmp_path):
    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", SETTINGS)
    for i in (0, 1, 2, 5, 6, 10):  # seq 1 2 3 6 7 11: 4-5 and 8-10 never arrived
        w.add(_joint(i), 1.0 + i)
    w.add(_joint(11, dof=7), 12.0)  # a different shape: kept as a NaN row, counted
    health = w.finish()
    assert health["gaps"] == 5 and health["gap_events"] == 2
    assert health["shape_changes"] == 1 and health["stalls"] == 6  # every arrival was > 0.5 s after the last
    data = layout.read_stream(layout.stream_groups(ep)["state/left_arm"])
    assert np.isnan(data["position"][-1]).all() and not np.isnan(data["position"][:-1]).any()


def test_strings_bools_and_empty_arrays(tmp_path):
    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "head/target", SETTINGS)
    for i in range(40):
        m = HeadTarget(action=np.full(9, i, float), segment="head", representation="xyz_rot6d", pose_age=0.01, position=np.zeros(6), target=np.zeros(9),
                       position_error=0.001 * i, rotation_error=0.0, clamped=i % 2 == 0, holding=False)
        m.seq = i + 1
        w.add(m, float(i))
    w.finish()
    neck = StreamWriter(ep, "state/neck", SETTINGS)  # a group without gripper: an empty field
    for i in range(5):
        m = _joint(i)
        m.gripper = np.zeros(0)
        neck.add(m, float(i))
    neck.finish()
    groups = layout.stream_groups(ep)
    head = layout.read_stream(groups["head/target"])
    assert list(head["segment"][:2]) == ["head", "head"] and head["clamped"].dtype == bool
    assert head["clamped"][:4].tolist() == [True, False, True, False]
    assert layout.read_stream(groups["state/neck"])["gripper"].shape == (5, 0)


def test_images_within_codec_error_and_depth_lossless(tmp_path):
    from modpack.sim.camera import SyntheticCamera

    _, ep = _episode(tmp_path)
    cam = SyntheticCamera(320, 240, depth=True)
    rgb, depth = StreamWriter(ep, "camera/head", SETTINGS), StreamWriter(ep, "camera/head/depth", SETTINGS)
    frames, depths = [], []
    for i in range(45):
        f = CameraFrame(capture_stamp=10.0 + i / 30, image=cam.render(0.01 * i, 0.0))
        d = DepthFrame(capture_stamp=10.0 + i / 30, depth=cam.render_depth(0.01 * i, 0.0))
        f.seq = d.seq = i + 1
        frames.append(f.image)
        depths.append(d.depth)
        rgb.add(f, 20.0 + i / 30)
        depth.add(d, 20.0 + i / 30)
        if i == 29:
            rgb.flush()
            depth.flush()
    rgb.finish()
    depth.finish()
    groups = layout.stream_groups(ep)
    back = layout.read_stream(groups["camera/head"])
    err = back["image"].astype(float) - np.stack(frames)
    psnr = 10 * np.log10(255.0 ** 2 / np.mean(err ** 2))
    assert psnr > 30.0  # JPEG q95 on the synthetic (noisy) scene; identical frames would be inf
    np.testing.assert_allclose(back["t"], 10.0 + np.arange(45) / 30)
    np.testing.assert_array_equal(layout.read_stream(groups["camera/head/depth"])["depth"], np.stack(depths))


def test_recovery_trims_to_flushed_rows_and_removes_partial_files(tmp_path):
    ds, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", SETTINGS)
    for i in range(600):
        w.add(_joint(i), float(i))
    w.flush()
    # a crash between growing the arrays and setting `rows`: longer arrays, a leftover temp file
    arrays = layout.stream_arrays(zarr.open_group(str(layout.stream_path(ep, "state/left_arm")), mode="r+"))
    for arr in arrays.values():
        arr.resize((900, *arr.shape[1:]))
    (layout.stream_path(ep, "state/left_arm") / "position" / "c" / "x.partial").write_bytes(b"half")
    assert recovery.uncommitted(ds) == [ep]
    summary = recovery.recover(ep)
    assert summary["rows"] == {"state/left_arm": 600} and summary["partial_files_removed"] == 1
    assert recovery.uncommitted(ds) == [] and layout.read_commit(ep)["recovered"] is True
    data = layout.read_stream(layout.stream_groups(ep)["state/left_arm"])
    assert all(len(v) == 600 for v in data.values())
    assert all(a.shape[0] == 600 for a in layout.stream_arrays(layout.stream_groups(ep)["state/left_arm"]).values())
    np.testing.assert_array_equal(data["seq"], np.arange(1, 601))


def test_discard_removes_only_that_episode(tmp_path):
    ds, ep1 = _episode(tmp_path)
    layout.write_commit(ep1, {"episode": ep1.name})
    ep2 = layout.create_episode(ds, layout.next_episode_name(ds), {})
    recovery.discard(ep2)
    assert layout.episode_names(ds) == [ep1.name]
    with pytest.raises(layout.LayoutError):
        layout.remove_episode(ds)  # never the dataset itself


def test_check_names_a_corrupted_chunk_and_the_rest_still_loads(tmp_path):
    ds, ep1 = _episode(tmp_path)
    for ep in (ep1, layout.create_episode(ds, layout.next_episode_name(ds), {})):
        w = StreamWriter(ep, "state/left_arm", SETTINGS)
        for i in range(300):
            w.add(_joint(i), float(i))
        w.finish()
        layout.write_commit(ep, {"episode": ep.name})
    shard = layout.stream_path(ep1, "state/left_arm") / "position" / "c" / "0" / "0"
    raw = bytearray(shard.read_bytes())
    raw[10] ^= 0xFF  # one flipped byte inside the first chunk's data
    shard.write_bytes(bytes(raw))
    results = {e.name: check_episode(e) for e in Dataset(ds).episodes()}
    bad = results["episode_000001"]
    assert not bad.ok and len(bad.problems) == 1
    assert "state/left_arm/position rows 0-" in bad.problems[0] and "does not decode" in bad.problems[0]
    assert results["episode_000002"].ok and results["episode_000002"].rows == 300 * 7
    ok = Dataset(ds).episode("2").read("state/left_arm")
    assert len(ok["position"]) == 300


def test_check_names_a_missing_shard_file(tmp_path):
    """A shard file lost (a copy of the dataset cut short) reads back as the fill value, zeros
    that look like data: check names it, the other arrays and episodes still check."""
    ds, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", OmegaConf.merge(SETTINGS, {"shard_seconds": 1.0}))
    for i in range(1500):
        w.add(_joint(i), 20.0 + i * 0.002)
        if i % 500 == 499:
            w.flush()
    w.finish()
    layout.write_commit(ep, {"episode": ep.name})
    folder = layout.stream_path(ep, "state/left_arm") / "velocity"
    _, _, key = layout.shard_keys(zarr.open_array(str(folder), mode="r"), 0, 1500)[1]
    (folder / key).unlink()
    result = check_episode(Dataset(ds).episodes()[0])
    assert len(result.problems) == 1, result.problems
    assert result.problems[0].startswith("state/left_arm/velocity rows ") and f"shard file {key} is missing" in result.problems[0]


def test_commit_marker_is_json_and_atomic(tmp_path):
    _, ep = _episode(tmp_path)
    layout.write_commit(ep, {"episode": ep.name, "rows": {"a": 1}})
    assert json.loads((ep / layout.COMMIT_FILE).read_text())["rows"] == {"a": 1}
    assert not list(ep.glob(".*.tmp"))
