"""The writers' codec pipeline (recording/write_pipeline.py): rows through zarrs' Rust pipeline
into obstore's store, RGB frames through zarr-python's; each flush replaces a shard
file whole, as the crash-safety contract needs; a failed write is one line naming the system's
error; the files read back through zarr-python's own pipeline."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from omegaconf import OmegaConf

from modpack.bus.messages import CameraFrame, JointState
from modpack.config.schema import RecordConfig
from modpack.recording import layout, recovery, write_pipeline
from modpack.recording.stream_writer import StreamWriteError, StreamWriter, _describe
from tests.test_record_storage import _episode, _joint as storage_joint


def _settings(**kw):
    return OmegaConf.structured(RecordConfig(**kw))


def _joint(i: int) -> JointState:
    return storage_joint(i, dof=7)


def _pipelines(writer: StreamWriter) -> dict[str, str]:
    return {name: type(a._async_array.codec_pipeline).__name__ for name, a in writer.arrays.items()}


def _shard_files(folder):
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "zarr.json")


def test_rows_go_through_zarrs_and_rgb_frames_through_zarr_python(tmp_path):
    from modpack.sim.camera import SyntheticCamera

    _, ep = _episode(tmp_path)
    joints, camera = StreamWriter(ep, "state/left_arm", _settings()), StreamWriter(ep, "camera/head", _settings())
    cam = SyntheticCamera(64, 48)
    for i in range(1200):
        joints.add(_joint(i), 20.0 + i * 0.002)
        if i % 40 == 0:
            frame = CameraFrame(capture_stamp=10.0 + i / 500, image=cam.render(0.01 * i, 0.0))
            frame.seq = i // 40 + 1
            camera.add(frame, 20.0 + i * 0.002)
        if i in (399, 799):
            joints.flush()
            camera.flush()
    assert set(_pipelines(joints).values()) == {"ZarrsCodecPipeline"}, _pipelines(joints)
    frames = _pipelines(camera)
    assert frames.pop("image") == "BatchedCodecPipeline" and set(frames.values()) == {"ZarrsCodecPipeline"}, frames
    joints.finish()
    camera.finish()
    back = layout.read_stream(layout.stream_groups(ep)["state/left_arm"])  # zarr-python's pipeline reads
    np.testing.assert_array_equal(back["seq"], np.arange(1, 1201))
    np.testing.assert_array_equal(back["position"], np.stack([np.full(7, 0.01 * i) for i in range(1200)]))
    np.testing.assert_array_equal(back["effort"][:, 0], -np.arange(1200.0))
    frames_back = layout.read_stream(layout.stream_groups(ep)["camera/head"])
    assert len(frames_back["image"]) == 30
    np.testing.assert_array_equal(frames_back["seq"], np.arange(1, 31))
    np.testing.assert_allclose(frames_back["t"], 10.0 + np.arange(0, 1200, 40) / 500)


def test_the_zarr_setting_keeps_zarr_pythons_pipeline(tmp_path):
    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", _settings(write_pipeline="zarr"))
    for i in range(100):
        w.add(_joint(i), float(i))
    w.finish()
    assert set(_pipelines(w).values()) == {"BatchedCodecPipeline"}
    assert len(layout.read_stream(layout.stream_groups(ep)["state/left_arm"])["seq"]) == 100


@pytest.mark.parametrize("pipeline", ["zarrs", "zarr"])
def test_each_flush_replaces_the_shard_file_whole(tmp_path, pipeline):
    """A flush rewrites the shard it ends in. Rewritten in place (zarrs' own filesystem store
    truncates, then writes), a writer killed in between loses every row of that shard, up to
    record.shard_seconds of them. Written beside it and renamed into place, the file is either
    the old shard or the new one: its inode changes with every flush."""
    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", _settings(write_pipeline=pipeline), fsync=False)
    folder = layout.stream_path(ep, "state/left_arm") / "position"
    inodes = []
    for flush in range(4):
        for i in range(flush * 200, (flush + 1) * 200):
            w.add(_joint(i), 20.0 + i * 0.002)
        w.flush()
        shards = _shard_files(folder)
        assert len(shards) == 1, shards  # one shard holds all four flushes (record.shard_seconds)
        inodes.append(os.stat(shards[0]).st_ino)
    assert all(a != b for a, b in zip(inodes, inodes[1:])), inodes
    assert not [p for p in folder.rglob("*") if "#" in p.name or p.name.endswith(".partial")]
    w.finish()


@pytest.mark.parametrize("pipeline", ["zarrs", "zarr"])
def test_a_shard_of_only_the_fill_value_still_has_its_file(tmp_path, pipeline):
    """zarrs writes no file for a shard whose every value is the fill value (it ignores
    write_empty_chunks), and replaces such a shard's file by none. Read back the rows are the
    same, but so would a shard file lost later be, and `data check` names a missing one. The
    writer gives such a shard its file, over several flushes into the same shard and across a
    shard boundary. Floats are filled with NaN, so an arm at rest's zeros are written once, by
    zarrs; a field NaN all along (stored so when its shape changes) is the fill value."""
    from modpack.datasets.check import check_episode
    from modpack.datasets.reader import Episode

    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", _settings(write_pipeline=pipeline, shard_seconds=1.0), fsync=False)
    sent = []
    for flush in range(5):
        for i in range(flush * 300, (flush + 1) * 300):
            m = _joint(i)
            m.effort, m.gripper = np.zeros(7), np.full(1, np.nan)  # at rest; the fill value
            sent.append(m)
            w.add(m, 20.0 + i * 0.002)
        w.flush()
    w.finish()
    folder = layout.stream_path(ep, "state/left_arm")
    keys = layout.shard_keys(w.arrays["gripper"], 0, len(sent))
    assert len(keys) == 3, keys  # the rows span shards
    for name, arr in w.arrays.items():
        for _, _, key in layout.shard_keys(arr, 0, len(sent)):
            assert (folder / name / key).is_file(), (name, key, _shard_files(folder / name))
    result = check_episode(Episode(ep))
    assert result.problems == ["not committed (recover or discard it)"], result.problems
    # zarrs wrote no gripper shard (each flush's rewrite left it without a file again): the writer
    # wrote each shard a flush went into (the effort's zeros needed none); zarr-python writes them itself
    if pipeline == "zarrs":
        assert w.skipped_shards_written >= 5 + len(keys) - 1, w.skipped_shards_written
    else:
        assert w.skipped_shards_written == 0
    back = layout.read_stream(layout.stream_groups(ep)["state/left_arm"])
    np.testing.assert_array_equal(back["effort"], np.zeros((len(sent), 7)))
    np.testing.assert_array_equal(back["gripper"], np.full((len(sent), 1), np.nan))
    np.testing.assert_array_equal(back["position"], np.stack([m.position for m in sent]))


def test_recovery_gives_a_file_to_a_shard_a_crash_left_without_one(tmp_path):
    """zarrs removes the file of a shard that a flush leaves holding only the fill value; the
    writer writes it back after. Killed in between, the episode's shard has no file: recovery
    writes it, so the recovered episode checks."""
    from modpack.datasets.check import check_episode
    from modpack.datasets.reader import Episode

    _, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", _settings(shard_seconds=1.0), fsync=False)
    for i in range(900):
        m = _joint(i)
        m.gripper = np.full(1, np.nan)
        w.add(m, 20.0 + i * 0.002)
        if i in (299, 599, 899):
            w.flush()
    folder = layout.stream_path(ep, "state/left_arm") / "gripper"
    for _, _, key in layout.shard_keys(w.arrays["gripper"], 0, 900):
        (folder / key).unlink()  # as the crash would leave them
    recovery.recover(ep)
    result = check_episode(Episode(ep))
    assert result.ok, result.problems
    assert Episode(ep).read("state/left_arm")["gripper"].shape == (900, 1)


def test_recovery_removes_the_files_a_write_was_staging(tmp_path):
    ds, ep = _episode(tmp_path)
    w = StreamWriter(ep, "state/left_arm", _settings(), fsync=False)
    for i in range(300):
        w.add(_joint(i), float(i))
    w.flush()
    shard = _shard_files(layout.stream_path(ep, "state/left_arm") / "position")[0]
    (shard.parent / f"{shard.name}#3").write_bytes(b"half a shard")  # object_store's name while it writes
    summary = recovery.recover(ep)
    assert summary["partial_files_removed"] == 1 and summary["rows"] == {"state/left_arm": 300}
    assert not [p for p in ep.rglob("*#*")]
    np.testing.assert_array_equal(layout.read_stream(layout.stream_groups(ep)["state/left_arm"])["seq"],
                                  np.arange(1, 301))


def test_a_failed_write_is_one_line_with_the_systems_words():
    zarrs_error = RuntimeError("Generic LocalFileSystem error: Unable to copy data to file: "
                               "No space left on device (os error 28)")
    assert _describe(zarrs_error) == "No space left on device (OSError)"
    obstore_error = Exception("Generic LocalFileSystem error: Unable to open file /d/zarr.json#1: "
                              "Permission denied (os error 13)")
    assert _describe(obstore_error) == "Permission denied (PermissionError)"
    assert _describe(OSError(13, "Permission denied")) == "Permission denied (PermissionError)"  # zarr-python's
    assert _describe(ValueError("bad row")) == "ValueError: bad row"
    assert write_pipeline.os_error(RuntimeError("no errno here")) is None


def test_a_full_disk_under_zarrs_is_a_write_error_not_a_traceback(tmp_path):
    """The real ENOSPC, from a tmpfs of 1 MB (mounted as root, as CI runs)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root (CI runs as root)")
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        _, ep = _episode(disk)
        w = StreamWriter(ep, "state/left_arm", _settings(), fsync=False)
        rng = np.random.default_rng(0)
        with pytest.raises(StreamWriteError) as failed:
            for i in range(200_000):
                m = _joint(i)
                m.position = rng.random(7)  # incompressible
                w.add(m, float(i))
                if i % 5000 == 4999:
                    w.flush()
        assert str(failed.value) == "state/left_arm: No space left on device (OSError)", str(failed.value)
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def test_zarr_pythons_own_pool_is_left_as_it_was(tmp_path):
    """zarrs reads its thread count from zarr's threading.max_workers, which also sizes the pool
    zarr-python makes at its next I/O call: the camera frames' codecs would be left one thread.
    In a fresh process, after joint rows and frames are written, zarr-python made no pool of its
    own (asyncio's default one, of the machine's size, runs its codecs)."""
    script = textwrap.dedent(f"""
        import numpy as np
        from pathlib import Path
        import zarr.core.sync
        from tests.test_write_pipeline import _episode, _joint, _settings
        from modpack.bus.messages import CameraFrame
        from modpack.recording.stream_writer import StreamWriter
        _, ep = _episode(Path({str(tmp_path)!r}))
        j, c = StreamWriter(ep, "state/left_arm", _settings()), StreamWriter(ep, "camera/head", _settings())
        for i in range(300):
            j.add(_joint(i), float(i))
            f = CameraFrame(capture_stamp=float(i), image=np.zeros((8, 8, 3), np.uint8)); f.seq = i + 1
            c.add(f, float(i))
            if i % 100 == 99:
                j.flush(); c.flush()
        j.finish(); c.finish()
        print(zarr.core.sync._executor)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                         cwd=os.path.dirname(os.path.dirname(__file__)))
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "None", out.stdout
