"""Recording in the physics simulation: each episode starts from a reset of the task seeded
with the episode's number, and an unattended episode's outcome is the task's success check
(read from `sim/state`), kept with the seed and scenario in the episode's metadata."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import zarr

from modpack.bus.messages import SimState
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
