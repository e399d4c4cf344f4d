"""`modpack deploy` as a user runs it: a checkpoint for another robot, layout or camera set is
one line; with real processes (bridge, policy, player, recorder) a policy that emits NaN
leaves the robot holding, a slow policy never stalls the command stream, and in the MuJoCo
world a seeded evaluation prints and saves success by scenario."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from modpack.bus import keys
from modpack.config import compose
from modpack.datasets.reader import Dataset
from modpack.datasets.synthetic_episodes import write_dataset
from modpack.policy.train import Trainer

TINY = ["task.cameras=[head]", "policy.use_depth=false", "policy.encoder_layers=1", "policy.image_size=32", "policy.n_emb=64",
        "policy.n_layer=2", "policy.batch_size=8", "policy.workers=0", "policy.warmup_steps=10", "policy.num_inference_steps=4"]
SMALL_CAMERAS = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
                 for k, v in (("width", 160), ("height", 120), ("rate_hz", 15))]
MODPACK = [sys.executable, "-m", "modpack.cli.main"]
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    root = tmp_path_factory.mktemp("deploy")
    data = root / "data" / "cloth"
    write_dataset(data, compose(["robot=arx5", "task=cloth"]), episodes=2, seconds=2.0)
    cfg = compose(["robot=arx5", "task=cloth", f"train.dataset={data}", f"train.out={root / 'run'}", "policy.max_steps=3", *TINY])
    return Trainer(cfg, say=lambda line: None).run().checkpoint


def _deploy(args, port, timeout=240):
    # start-up on a loaded host: the bridge and the MuJoCo renderer took over 60 s to be ready
    cmd = [*MODPACK, "deploy", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=120", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO)


def _one_line_exit_2(proc):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_deploy_without_a_checkpoint_is_one_line(port):
    line = _one_line_exit_2(_deploy([], port))
    assert "checkpoint=PATH" in line


def test_a_checkpoint_for_another_robot_is_one_line(ckpt, port):
    line = _one_line_exit_2(_deploy([f"checkpoint={ckpt}", "robot=rby1m"], port))
    assert "trained with robot.name=arx5" in line and "rby1m" in line


def test_an_override_against_the_trained_cameras_is_one_line(ckpt, port):
    line = _one_line_exit_2(_deploy([f"checkpoint={ckpt}", "task.cameras=[head,left_wrist]"], port))
    assert "task.cameras=['head']" in line


def test_a_checkpoint_with_another_action_layout_is_one_line(ckpt, tmp_path, port):
    payload = torch.load(ckpt, map_location="cpu", weights_only=True)
    payload["layout"] = [s for s in payload["layout"] if s["name"] != "base"]  # written for a robot without a base
    foreign = tmp_path / "foreign.pt"
    torch.save(payload, foreign)
    line = _one_line_exit_2(_deploy([f"checkpoint={foreign}"], port))
    assert "is for arx5, 23-D action" in line and "26-D action" in line


def test_unattended_rollouts_need_a_simulated_robot(ckpt, port):
    line = _one_line_exit_2(_deploy([f"checkpoint={ckpt}", "robot.bridge.remote=true", "episodes=3"], port))
    assert "only a simulated robot may" in line


def _why(proc) -> str:
    """The run's stop line and process table, and the end of its output."""
    return proc.stdout[:2500] + "\n...\n" + proc.stdout[-1500:] + proc.stderr[-2000:]


def _rollout(root: Path):
    eps = Dataset(root / "cloth_rollouts").episodes(committed_only=True)
    assert len(eps) == 1, [e.name for e in eps]
    return eps[0]


def _player_states(ep):
    data = ep.read("deploy/player", ["t", "recv", "phase", "holds", "reason"])
    return data


@pytest.mark.slow
def test_a_policy_that_emits_nan_leaves_the_robot_holding(ckpt, tmp_path, port):
    # The NaN comes with the second chunk and the halt ends the rollout, so a long duration costs
    # nothing; with 8 s, `make test-loaded` (with more load than one process beside it) once
    # ended the rollout before the second chunk came: a failure, but not halted.
    proc = _deploy([f"checkpoint={ckpt}", f"record.root={tmp_path}", "episodes=1", "duration=30",
                    "deploy.policy_process=tests.deploy_doubles:NanPolicy", "deploy.min_ramp_s=0.5", *SMALL_CAMERAS], port)
    assert proc.returncode == 0, _why(proc)
    ep = _rollout(tmp_path)
    assert ep.outcome == "failure"  # the player stopped the rollout
    states = _player_states(ep)
    halted = [i for i, p in enumerate(states["phase"]) if p == "halted"]
    assert halted and "non-finite action" in states["reason"][halted[0]]
    halted_at = float(states["recv"][halted[0]])
    sent = ep.read(keys.command_stream("left_arm"), ["recv"])["recv"]
    assert len(sent) > 20 and float(sent.max()) <= halted_at + 0.05  # nothing was sent after the halt
    assert "holding" in proc.stdout.split("bridge safety")[1].split("\n")[4]  # the bridge holds the robot


@pytest.mark.slow
def test_a_slow_policy_never_stalls_the_command_stream(ckpt, tmp_path, port):
    proc = _deploy([f"checkpoint={ckpt}", f"record.root={tmp_path}", "episodes=1", "duration=9",
                    "deploy.policy_process=tests.deploy_doubles:SlowPolicy", "deploy.min_ramp_s=0.5", "deploy.ramp_speed=3",
                    *SMALL_CAMERAS], port)
    assert proc.returncode == 0, _why(proc)
    ep = _rollout(tmp_path)
    chunks = ep.read("deploy/chunk", ["recv", "inference_ms"])
    assert len(chunks["recv"]) >= 3 and np.all(chunks["inference_ms"] >= 1400)  # each chunk 1.5 s late
    sent = ep.read(keys.command_stream("left_arm"), ["t", "recv", "position"])
    first, last = float(sent["recv"][0]), float(sent["recv"][-1])
    assert last - first > 4.0  # it ramped, played and held for seconds
    gaps = np.diff(sent["recv"])
    # the command stream kept its 100 Hz while each chunk took 1.5 s: no gap near the policy's
    # delay (a loaded host may delay a tick; 1.0 s is far below the 1.5 s a stalled stream shows)
    assert gaps.max() < 1.0, gaps.max()
    states = _player_states(ep)
    assert max(states["holds"]) >= 1  # a chunk ran out before the next came ...
    holds = 0
    # ... and while it held, the command stood still. Timed by the player's own stamps (`t`) of
    # its states and commands, not by when the recorder received them: a loaded host once held
    # the recorder's delivery of the commands back past the next state, and the commands of the
    # ramp were taken for ones sent while holding.
    sent_at = sent["t"]
    for k in range(len(states["phase"]) - 1):
        if states["phase"][k] == "holding" and states["phase"][k + 1] != "holding":
            start = max(float(states["t"][j]) for j in range(k + 1) if states["phase"][j] != "holding") + 0.35
            end = float(states["t"][k + 1]) - 0.05
            inside = (sent_at > start) & (sent_at < end)
            if inside.sum() > 5:
                held = sent["position"][inside]
                assert np.array_equal(held, np.repeat(held[:1], len(held), axis=0))
                holds += 1
    assert holds >= 1


@pytest.mark.slow
def test_a_seeded_evaluation_in_the_physics_world_reports_success_by_scenario(ckpt, tmp_path, port):
    out = tmp_path / "eval"
    proc = _deploy([f"checkpoint={ckpt}", "robot.bridge.backend=mujoco", f"record.root={tmp_path}", "episodes=2",
                    "duration=4", f"deploy.out={out}", "deploy.ramp_speed=3", *SMALL_CAMERAS], port, timeout=300)
    assert proc.returncode == 0, _why(proc)
    result = json.loads((out / "evaluation.json").read_text())
    assert result["total"] == 2 and result["task"] == "cloth"
    # the rollout table's first two seeds, each episode's own scenario, scored by the task
    from modpack.tasks.base import scenario_for_seed
    from modpack.tasks.cloth import ClothTask

    seeds = [e["seed"] for e in result["episodes"]]
    assert [e["scenario"] for e in result["episodes"]] == [scenario_for_seed(ClothTask.rollout_split, s).as_dict() for s in seeds]
    assert sum(r["total"] for r in result["by_scenario"]) == 2
    assert (out / "success.png").stat().st_size > 1000
    assert "success by scenario" in proc.stdout
    rollouts = Dataset(tmp_path / "cloth_rollouts").episodes(committed_only=True)
    assert len(rollouts) == 2
    streams = set(rollouts[0].streams)
    assert {"camera/head", "state/left_arm", "cmd/left_arm", "cmd/neck", "cmd/base", "deploy/chunk"} <= streams
    assert rollouts[0].attrs["sim"]["split"] == "rollout"
