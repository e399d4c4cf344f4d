"""The MuJoCo follower in the running stack: the supervisor starts the bridge and its camera
renderer beside the scripted operator; rendered frames (RGB and depth) arrive on the bus
stamped with the physics state they show, the simulation keeps to the wall clock, and
`sim/reset` starts a new seeded episode (the robot back at home, the scenario of the seed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from modpack.bus import keys
from modpack.bus.messages import CameraFrame, DepthFrame, JointState, SimReset, SimState
from modpack.config import compose
from modpack.runtime.plan import plan_teleop
from modpack.runtime.supervisor import Supervisor
from modpack.tasks.base import scenario_for_seed
from modpack.tasks.cloth import ClothTask
from tests.conftest import free_port

pytestmark = pytest.mark.slow

SMALL = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
         for k, v in (("width", 160), ("height", 120))]


def test_renderer_frames_reset_and_real_time(hermetic_home):
    cfg = compose(["robot=arx5", "robot.bridge.backend=mujoco", "task=cloth", "operator=scripted",
                   "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", *SMALL])
    specs = plan_teleop(cfg)
    assert [s.name for s in specs] == ["bridge", "renderer", "operator"]
    seen: dict = {"rgb": [], "depth": [], "state": [], "arm": []}
    phase = {}

    def on_tick(sup: Supervisor) -> None:
        bus = sup.bus
        if bus is None:
            return
        if "subs" not in phase:
            phase["subs"] = [
                bus.subscribe(keys.camera_stream("head"), CameraFrame, lambda m: seen["rgb"].append(m)),
                bus.subscribe(keys.depth_stream("head"), DepthFrame, lambda m: seen["depth"].append(m)),
                bus.subscribe(keys.SIM_STATE, SimState, lambda m: seen["state"].append(m)),
                bus.subscribe(keys.state_stream("right_arm"), JointState, lambda m: seen["arm"].append(m)),
            ]
            phase["reset_pub"] = bus.publisher(keys.SIM_RESET, SimReset)
        if sup.phase != "running":
            return
        if "reset_at" not in phase and len(seen["rgb"]) >= 20:
            phase["reset_at"] = len(seen["state"])
            phase["reset_pub"].put(SimReset(seed=7))
        if "reset_at" in phase and any(s.seed == 7 for s in seen["state"][phase["reset_at"]:]):
            if len([s for s in seen["state"] if s.seed == 7]) > 60:
                sup.request_stop("test done")

    report = Supervisor(cfg, specs, on_tick=on_tick).run(duration=90.0)
    assert report.ok, report.failures
    assert report.stopped_by == "test done", "the reset was never seen in sim/state"
    # Frames: the configured size, RGB beside a depth image of the same exposure.
    rgb, depth = seen["rgb"][-1], seen["depth"][-1]
    assert rgb.image.shape == (120, 160, 3) and depth.depth.shape == (120, 160)
    assert {f.capture_stamp for f in seen["depth"]} <= {f.capture_stamp for f in seen["rgb"]}
    assert rgb.image.std() > 5, "a rendered scene, not a blank frame"
    valid = depth.depth[depth.depth > 0]
    assert valid.size and 100 < np.median(valid) < 10000, "depth in millimetres, in the room"
    states = {s.stamp for s in seen["state"]}
    assert all(f.capture_stamp in states for f in seen["rgb"][-5:]), "each frame carries its physics state's stamp"
    # Real time: simulated seconds keep to wall-clock seconds (late ticks catch up).
    before = [s for s in seen["state"] if s.seed == 0]
    (w0, s0), (w1, s1) = (before[len(before) // 4].stamp, before[len(before) // 4].sim_time), \
        (before[-1].stamp, before[-1].sim_time)
    assert 0.8 < (s1 - s0) / (w1 - w0) < 1.2
    # The reset: simulated time starts again and the report names seed 7's scenario.
    after = [s for s in seen["state"] if s.seed == 7]
    assert after[0].sim_time < 1.0
    reports = [json.loads(s.task) for s in after if s.task]
    assert reports and reports[-1]["seed"] == 7
    assert reports[-1]["scenario"] == scenario_for_seed(ClothTask.demo_split, 7).as_dict()
