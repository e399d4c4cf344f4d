"""`modpack deploy --replay`: recorded episodes played back through deploy instead of a policy.

The anchor a replay plays at each request, which episodes a dataset offers for replay, the
one-line refusals, and, with real processes in the MuJoCo world, a recorded episode's arm
commands coming back out of the bridge's command stream on the recording's own clock, from
the recording's own seeded world."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from modpack.bus import keys
from modpack.config import compose
from modpack.datasets.reader import Dataset, DatasetError
from modpack.datasets.samples import episode_samples, observation_spec
from modpack.datasets.synthetic_episodes import write_episode
from modpack.deploy import replay_plan
from modpack.datasets import interpolate
from modpack.deploy.replay import rebase, replay_row
from modpack.recording import layout

MODPACK = [sys.executable, "-m", "modpack.cli.main"]
REPO = Path(__file__).resolve().parents[1]
# the synthetic recording's frames are 64 x 48; the replay renders at the recording's size
SMALL_CAMERAS = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
                 for k, v in (("width", 64), ("height", 48), ("rate_hz", 15))]


@given(st.lists(st.floats(0.02, 0.2), min_size=1, max_size=60), st.floats(-1.0, 20.0))
def test_the_replayed_anchor_is_the_nearest_as_far_into_the_recording(steps, elapsed):
    anchors = 100.0 + np.concatenate([[0.0], np.cumsum(steps)])
    row = replay_row(elapsed, anchors)
    assert 0 <= row < len(anchors)
    offsets = anchors - anchors[0]
    assert abs(offsets[row] - elapsed) <= np.min(np.abs(offsets - elapsed)) + 1e-12



POSE = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.1, 3.1))


@given(st.lists(POSE, min_size=1, max_size=8), POSE, POSE)
def test_a_rebased_chunk_decodes_from_the_observed_pose_to_the_recorded_target(relative, recorded, observed):
    """deploy.replay_base=recorded: whatever pose the robot observes, the decoded base target is
    the one recorded; the other action dimensions are untouched."""
    rows = np.array(relative, float)
    chunk = np.concatenate([np.full((len(rows), 2), 0.7), rows, np.full((len(rows), 1), -0.2)], axis=1)
    out = rebase(chunk, slice(2, 5), np.array(recorded), np.array(observed))
    want = interpolate.absolute_se2(rows, np.array(recorded))
    got = interpolate.absolute_se2(out[:, 2:5], np.array(observed))
    assert np.allclose(got[:, :2], want[:, :2], atol=1e-9)
    assert np.allclose(interpolate.wrap(got[:, 2] - want[:, 2]), 0.0, atol=1e-9)
    assert np.array_equal(out[:, [0, 1, 5]], chunk[:, [0, 1, 5]])
    assert rebase(chunk, None, np.array(recorded), np.array(observed)) is chunk

def _episode(dataset: Path, cfg, seconds: float, seed: int, sim: dict | None, outcome: str = "success") -> Path:
    ep = write_episode(dataset, cfg, seconds, seed, outcome=outcome)
    attrs = {"duration_s": seconds}
    if sim is not None:
        attrs["sim"] = sim
    layout.update_episode_attrs(ep, attrs)
    return ep


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    cfg = compose(["robot=arx5", "task=cloth", "robot.bridge.backend=mujoco", *SMALL_CAMERAS])
    path = tmp_path_factory.mktemp("replay") / "cloth"
    layout.open_dataset(path, "cloth")
    _episode(path, cfg, 7.0, 0, {"seed": 7, "split": "demo", "success": True})            # 1: replayable
    _episode(path, cfg, 1.0, 1, None)                                                      # 2: not simulated
    _episode(path, cfg, 1.0, 2, {"seed": 3, "split": "demo", "success": False}, "failure")  # 3: a failure
    _episode(path, cfg, 1.0, 3, {"seed": 4, "split": "rollout", "success": True})          # 4: a policy's rollout
    return path


def test_a_dataset_offers_its_simulated_successes_and_an_episode_folder_any_simulated_one(dataset):
    assert [e.name for e in replay_plan.episodes_to_replay(str(dataset))] == ["episode_000001"]
    assert [e.name for e in replay_plan.episodes_to_replay(str(dataset / "episode_000003"))] == ["episode_000003"]
    for name in ("episode_000002", "episode_000004"):
        with pytest.raises(DatasetError, match="seeded simulated world"):
            replay_plan.episodes_to_replay(str(dataset / name))
    with pytest.raises(DatasetError, match="no dataset"):
        replay_plan.episodes_to_replay(str(dataset / "missing"))
    assert replay_plan.seeds(replay_plan.episodes_to_replay(str(dataset))) == [(str(dataset / "episode_000001"), 7)]


def test_a_replays_rollout_runs_the_recording_its_ramp_and_the_settling(dataset):
    chosen = replay_plan.episodes_to_replay(str(dataset))  # one episode of 7 s
    assert replay_plan.rollout_duration(chosen, 60.0, 0.5) == 13.0  # 7 + 0.5 + 5, in whole seconds
    assert replay_plan.rollout_duration(chosen, 60.0, 20.0) == 32.0  # a slow safe start is waited for


def test_a_dataset_named_by_its_task_is_found_under_record_root(dataset):
    """`--replay cloth record.root=R` replays R/cloth, where `modpack record ... record.root=R` wrote it."""
    from modpack.cli.stages.deploy import compose_replay

    cfg, plays = compose_replay("cloth", [f"record.root={dataset.parent}", "episodes=1"])
    assert plays == [(str(dataset / "episode_000001"), 7)] and cfg.episodes == 1


def test_every_episode_of_a_replayed_dataset_is_checked_before_the_robot_moves(tmp_path, capsys):
    """The replay adopts the first episode's recorded settings: an episode recorded otherwise
    (a dataset appended to with other cameras), or one whose streams cannot be synchronised,
    is named before anything starts, not when its turn comes with the robot running."""
    import typer
    from modpack.cli.stages.deploy import compose_replay

    cfg = compose(["robot=arx5", "task=cloth", "robot.bridge.backend=mujoco", *SMALL_CAMERAS])
    path = tmp_path / "cloth"
    layout.open_dataset(path, "cloth")
    _episode(path, cfg, 2.0, 0, {"seed": 7, "split": "demo", "success": True})
    other = compose(["robot=arx5", "task=cloth", "robot.bridge.backend=mujoco", *SMALL_CAMERAS,
                     "robot.cameras.head.width=80", "robot.cameras.head.height=60"])
    _episode(path, other, 2.0, 1, {"seed": 8, "split": "demo", "success": True})
    assert len(compose_replay(str(path), ["episodes=1"])[1]) == 1  # the first alone plays
    with pytest.raises(typer.Exit):
        compose_replay(str(path), [])
    assert "episode_000002 was recorded with a different robot.cameras" in capsys.readouterr().err
    # the same settings, but the second's head camera stream is gone
    alike = tmp_path / "alike"
    layout.open_dataset(alike, "cloth")
    _episode(alike, cfg, 2.0, 0, {"seed": 7, "split": "demo", "success": True})
    second = _episode(alike, cfg, 2.0, 1, {"seed": 8, "split": "demo", "success": True})
    import shutil

    shutil.rmtree(second / keys.camera_stream("head"))
    with pytest.raises(typer.Exit):
        compose_replay(str(alike), [])
    assert "episode_000002" in capsys.readouterr().err


def _deploy(args, port, timeout=300):
    cmd = [*MODPACK, "deploy", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=120", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO)


def _one_line_exit_2(proc) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_a_replay_outside_the_simulated_world_or_with_a_checkpoint_is_one_line(dataset, port):
    assert "robot.bridge.backend=mujoco" in _one_line_exit_2(
        _deploy(["--replay", str(dataset), "robot.bridge.backend=sim_kinematic"], port))
    assert "drop checkpoint=" in _one_line_exit_2(_deploy(["--replay", str(dataset), "checkpoint=x.pt"], port))
    assert "seeded simulated world" in _one_line_exit_2(_deploy(["--replay", str(dataset / "episode_000002")], port))
    assert "robot=arx5" in _one_line_exit_2(_deploy(["--replay", str(dataset), "robot=rby1m"], port))
    assert "observed, recorded" in _one_line_exit_2(_deploy(["--replay", str(dataset), "deploy.replay_base=odom"], port))


@pytest.mark.slow
def test_a_replayed_episode_commands_what_was_recorded_from_its_own_world(dataset, tmp_path, port):
    source = Dataset(dataset).episode("episode_000001")
    proc = _deploy(["--replay", str(source.path), f"record.root={tmp_path}", f"deploy.out={tmp_path / 'eval'}",
                    "deploy.ramp_speed=3", "deploy.min_ramp_s=0.5",
                    # a loaded host's renderer drew 6 of its 15 frames a second, with 1 s gaps: the
                    # simulated robot may wait for them (the test is of the commands, not the camera)
                    "deploy.max_observation_age=10"], port)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    replays = Dataset(tmp_path / "cloth_replays").episodes(committed_only=True)
    assert len(replays) == 1, proc.stdout[-3000:]
    ep = replays[0]
    assert ep.attrs["sim"]["seed"] == 7 and ep.attrs["sim"]["split"] == "demo"  # the recording's world

    cfg = compose(["robot=arx5", "task=cloth", "robot.bridge.backend=mujoco", *SMALL_CAMERAS])
    recorded = episode_samples(source, observation_spec(cfg))
    want = source.read(keys.command_stream("left_arm"), ["t", "position"])
    chunks = ep.read("deploy/chunk", ["t_obs", "request", "recv"])
    states = ep.read("deploy/player", ["phase", "request"])
    asked = int(states["request"][list(states["phase"]).index("playing")])  # the first request made playing
    first_obs = float(chunks["t_obs"][list(chunks["request"]).index(asked)])  # where the recording's clock starts
    sent = ep.read(keys.command_stream("left_arm"), ["t", "recv", "position"])
    # the commands a fresh chunk gave: a chunk plays from its observation's time on, and where
    # the renderer of a loaded host stalls, chunks come from an old frame and the robot holds
    # (as it would under a policy); those moments say nothing of the replay's clock
    playing = np.searchsorted(chunks["recv"], sent["recv"], side="right") - 1
    fresh = (playing >= 0) & (sent["t"] - chunks["t_obs"][np.clip(playing, 0, None)] < 0.6)
    later = fresh & (sent["t"] > first_obs + 1.0) & (sent["t"] < first_obs + 6.5)
    assert later.sum() > 60, later.sum()
    into = recorded.anchors[0] + (sent["t"][later] - first_obs)
    expected = np.stack([np.interp(into, want["t"], want["position"][:, j]) for j in range(want["position"].shape[1])], axis=1)
    error = np.abs(sent["position"][later] - expected)
    swing = np.ptp(expected, axis=0).max()
    assert swing > 0.3  # the recording moved: a held pose would not pass
    assert np.median(error) < 0.03 and np.percentile(error, 90) < 0.1, (np.median(error), np.percentile(error, 90))
