"""`modpack record` end to end: the issue's unattended command records two episodes of the whole
stack (arms, base, head on the simulated follower), and the dataset tools read them back."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr

from modpack.datasets.reader import Dataset
from tests.conftest import free_port

pytestmark = pytest.mark.slow

MODPACK = [sys.executable, "-m", "modpack.cli.main"]


def _run(args, timeout=600):
    return subprocess.run(MODPACK + args, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    # The command, with two changes for a two-core test machine: comm_retries as in the
    # other end-to-end tests (the machine can starve the servo emulator's process; issue 16), and
    # 320x240 cameras: at 640x480 the camera writer does not keep up beside the whole teleop
    # stack on two cores (the recorder's capacity target is still open in issue 12).
    cameras = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
               for k, v in (("width", 320), ("height", 240))]
    proc = _run(["record", "robot=arx5", "modules=[arms,base,head]", "operator=scripted", "task=cloth",
                 "episodes=2", "duration=10", f"record.root={root}", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", "modules.base.host=127.0.0.1", f"modules.base.port={free_port()}", "modules.arms.comm_retries=10",
                 *cameras])
    return root, proc


def test_two_unattended_episodes_are_committed_with_every_stream(recorded):
    root, proc = recorded
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    ds = Dataset(root / "cloth")
    eps = ds.episodes()
    assert [e.name for e in eps] == ["episode_000001", "episode_000002"]
    # no live view (not a terminal): a line as each episode closes
    assert "episode_000001: success" in proc.stdout and "committed (2 of 2)" in proc.stdout, proc.stdout
    for ep in eps:
        assert ep.committed and not ep.recovered and ep.outcome == "success"
        assert 9.5 <= ep.duration_s <= 11.0
        streams = set(ep.streams)
        expected = {"leader/left_arm", "leader/right_arm", "cmd/left_arm", "cmd/right_arm", "cmd/neck", "cmd/base",
                    "state/left_arm", "state/right_arm", "state/neck", "state/base", "head/target",
                    "camera/head", "camera/head/depth", "camera/left_wrist", "camera/right_wrist"}
        assert expected <= streams, expected - streams
        for stream in streams:
            data = ep.read(stream, ["t", "seq", "recv"])
            assert len(data["t"]) > 20, stream  # every stream flows (30 Hz cameras and up, for 10 s)
            assert np.all(np.diff(data["seq"]) > 0), stream  # in order, none twice
            assert np.all(np.diff(data["t"]) >= 0), stream
            assert np.all(data["recv"] >= data["t"]), stream  # received after it was captured (one clock)
        # an RGB-D frame and its depth share the exposure stamp
        rgb, depth = ep.read("camera/head", ["t"])["t"], ep.read("camera/head/depth", ["t"])["t"]
        assert len(np.intersect1d(rgb, depth)) >= min(len(rgb), len(depth)) - 2
        assert ep.read("camera/head", ["image"])["image"].shape[1:] == (240, 320, 3)
        assert ep.read("camera/head/depth", ["depth"])["depth"].dtype == np.uint16


def test_each_episode_keeps_how_it_was_made(recorded):
    root, _ = recorded
    ep = Dataset(root / "cloth").episode("1")
    a = ep.attrs
    assert a["task"] == "cloth" and "basket" in a["task_description"]
    assert "robot:" in a["config"] and "episodes: 2" in a["config"]
    assert a["versions"]["zarr"] and a["versions"]["numpy"]
    assert a["git_commit"] is None or len(a["git_commit"]) >= 40
    assert abs(a["wall_clock_offset"] - (a["started_wall"] - a["started_monotonic"])) < 1.0
    assert set(a["calibrations"]) == {"arms:arx5_6dof.yaml", "base:webxr_calibration.yaml"}
    health = ep.health("leader/left_arm")
    # the rate the stream kept, from its arrivals (a loaded host slows the arms loop: the
    # figure is what it kept, not a target)
    recv = ep.read("leader/left_arm", ["recv"])["recv"]
    assert health["rows"] == ep.rows("leader/left_arm") == len(recv) > 20, health
    assert abs(health["rate_hz"] - (len(recv) - 1) / (recv[-1] - recv[0])) < 0.01 * health["rate_hz"], health


def test_dataset_tools_read_it_back(recorded, tmp_path):
    root, _ = recorded
    check = _run(["data", "check", "cloth", "--root", str(root)])
    assert check.returncode == 0 and "2 of 2 episodes ok" in check.stdout, check.stdout + check.stderr
    info = _run(["data", "info", "cloth", "1", "--root", str(root)])
    assert info.returncode == 0 and "camera/head/depth" in info.stdout
    rrd = tmp_path / "ep1.rrd"
    view = _run(["data", "view", "cloth", "1", "--save", str(rrd), "--root", str(root)])
    assert view.returncode == 0, view.stderr
    assert rrd.stat().st_size > 100_000
    out = tmp_path / "replay.zarr"
    export = _run(["data", "export", "cloth", "--format", "replay-buffer", "--out", str(out), "--root", str(root)])
    assert export.returncode == 0, export.stderr
    buf = zarr.open_group(str(out), mode="r")
    ends = buf["meta/episode_ends"][:]
    # one row a tick of the task's 10 Hz over the span every stream covers; that span is most
    # of the 10 s, less what a loaded host delays a stream's first sample by (a camera's
    # first frame once 1.1 s)
    expected = []
    for ep in Dataset(root / "cloth").episodes():
        spans = []
        for stream in ep.streams:
            d = ep.read(stream, ["t", "recv"])
            on_recorder_clock = d["t"] + np.median(d["recv"] - d["t"])
            spans.append((on_recorder_clock[0], on_recorder_clock[-1]))
        overlap = min(b for _, b in spans) - max(a for a, _ in spans)
        assert 8.0 <= overlap <= 11.0, (ep.name, overlap)
        expected.append(int(np.floor(overlap * 10)) + 1)
    assert list(np.diff(ends, prepend=0)) == expected, (ends, expected)
    assert buf["data/action"].shape == (ends[-1], 26)  # arx5: base 3 + head 9 + 2 x (6 + 1)
    assert buf["data/camera_head"].shape == (ends[-1], 240, 320, 3)
    assert buf["data/state_left_arm_position"].shape == (ends[-1], 6)
    again = _run(["data", "export", "cloth", "--format", "replay-buffer", "--out", str(out), "--root", str(root)])
    assert again.returncode == 2 and "exists already" in again.stderr
    lerobot = tmp_path / "lerobot"
    export = _run(["data", "export", "cloth", "--format", "lerobot", "--out", str(lerobot), "--root", str(root)])
    assert export.returncode == 0, export.stderr
    info = json.loads((lerobot / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 2
    assert info["total_frames"] == ends[-1] and info["features"]["action"]["shape"] == [26]
    assert pq.read_table(lerobot / "data" / "chunk-000" / "file-000.parquet").num_rows == ends[-1]
    assert (lerobot / "videos" / "observation.images.head" / "chunk-000" / "file-000.mp4").stat().st_size > 10_000


def test_train_learns_from_the_recorded_episodes_and_its_checkpoint_samples(recorded, tmp_path):
    """Issue 14's done-means: `modpack train task=cloth` on what `modpack record` wrote (the
    scripted operator's episodes), then the checkpoint is loaded and sampled."""
    import torch

    from modpack.policy import checkpoint
    from modpack.policy.data import SampleDataset, TrainingData
    from modpack.policy.frames import FrameCache

    root, _ = recorded
    out = tmp_path / "run"
    tiny = ["policy.encoder_layers=1", "policy.image_size=32", "policy.n_emb=32", "policy.n_layer=1",
            "policy.batch_size=8", "policy.epochs=1", "policy.max_steps=4", "policy.workers=1"]
    proc = _run(["train", "task=cloth", f"record.root={root}", f"train.out={out}", *tiny], timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "2 training" in proc.stdout or "1 training and 1 validation" in proc.stdout, proc.stdout
    ckpt = checkpoint.load(out / "latest.pt")
    policy = checkpoint.build_policy(ckpt)
    cfg = checkpoint.config_of(ckpt)
    data = TrainingData(root / "cloth", cfg)
    cache = FrameCache(root / "cloth", data.split.train, data.spec.images, 32, float(cfg.policy.depth_max))
    sample = SampleDataset(data.split.train, data.spec, cache, 32, 100, False, 0)[(0, 5)]
    chunk = policy.sample({k: v[None] for k, v in sample.items()}, generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (1, 16, 26) and torch.isfinite(chunk).all()
