"""Recording in the physics simulation: each episode starts from a reset of the task seeded
with the episode's number, and an unattended episode's outcome is the task's success check
(read from `sim/state`), kept with the seed and scenario in the episode's metadata."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
import zarr

from modpack.bus.messages import SimState
from modpack.config import compose
from modpack.recording import layout
from modpack.recording.messages import WriterStatus
from modpack.recording.recorder import Recorder
from modpack.recording.sim_episodes import SimEpisodes
from modpack.tasks.base import scenario_for_seed
from modpack.tasks.cloth import ClothTask
from tests.conftest import free_port


class _Bus:
    def __init__(self):
        self.sent, self.callbacks = [], {}

    def publisher(self, key, kind):
        bus = self

        class Pub:
            def put(self, msg):
                bus.sent.append(msg)

        return Pub()

    def subscribe(self, key, kind, callback):
        self.callbacks[key] = callback


def _state(seed, success=None):
    task = "" if success is None else json.dumps({"seed": seed, "scenario": {}, "success": success})
    return SimState(seed=seed, sim_time=0.1, qpos=[0.0], mocap=[[0.0] * 7], task=task)


def test_outcome_is_the_tasks_check_of_the_episodes_own_seed():
    bus = _Bus()
    sim = SimEpisodes(bus)
    callback = bus.callbacks["sim/state"]
    callback(_state(0, success=True))
    assert not sim.ready(3) and bus.sent[-1].seed == 3, "a reset for the new seed is asked for"
    assert sim.outcome() == "success"  # still the old world: ready() said no
    callback(_state(3))  # the new seed, before its first report
    assert not sim.ready(3) and sim.outcome() is None
    callback(_state(3, success=False))
    assert sim.ready(3) and sim.outcome() == "failure"
    callback(_state(3, success=True))
    assert sim.outcome() == "success"


def test_the_verdict_is_the_checks_when_the_episode_stopped_not_when_its_writers_closed(tmp_path):
    """The world goes on while the writers close. A 25 s episode cut by its duration was
    labelled failure and kept sim.success True, read from the task's report once its writers
    had closed (beside three CPU-bound processes, while the expert went on to finish the task);
    deploy's evaluation counts sim.success, so a rollout's late success would count."""
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}", "episodes=1", "duration=1"])
    rec = Recorder(cfg, bus=None, name="recorder", options={"writers": ["writer-state"], "streams": ["leader/left_arm"]})
    bus = _Bus()
    rec.sim, rec.event_pub, rec.status_pub = SimEpisodes(bus), bus.publisher("e", None), bus.publisher("s", None)
    world = bus.callbacks["sim/state"]
    layout.open_dataset(rec.dataset, "cloth")  # (setup's)
    rec.writer_reports["writer-state"] = {"state": "ready"}
    world(_state(1, success=False))
    rec._start(time.monotonic())
    assert rec.state == "recording" and rec.episode == "episode_000001"
    rec.started -= 2.0  # its 1 s has passed
    rec.step(time.monotonic())
    assert rec.state == "closing" and rec.outcome == "failure"
    world(_state(1, success=True))  # the cloth lands while the writers close
    report = {"writer": "writer-state", "episode": "episode_000001", "state": "idle", "closed": ["episode_000001"]}
    rec._on_writer(WriterStatus(report=json.dumps(report)))
    rec.step(time.monotonic())
    assert rec.state == "done" and rec.done[-1]["committed"]  # (its one episode)
    attrs = zarr.open_group(str(tmp_path / "cloth" / "episode_000001"), mode="r").attrs
    assert attrs["outcome"] == "failure" and attrs["sim"]["success"] is False and attrs["sim"]["seed"] == 1


@pytest.mark.slow
def test_unattended_episodes_in_the_mujoco_world(tmp_path):
    cameras = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
               for k, v in (("width", 160), ("height", 120))]
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "record", "robot=arx5",
                           "robot.bridge.backend=mujoco", "task=cloth", "operator=scripted", "episodes=2",
                           "duration=3", f"record.root={tmp_path}", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", *cameras],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for number in (1, 2):
        attrs = zarr.open_group(str(tmp_path / "cloth" / f"episode_{number:06d}"), mode="r").attrs
        # the scripted joint sweep never puts the cloth in the basket: the check says failure
        assert attrs["outcome"] == "failure" and attrs["sim"]["success"] is False
        assert attrs["sim"]["seed"] == number
        assert attrs["sim"]["scenario"] == scenario_for_seed(ClothTask.demo_split, number).as_dict()
