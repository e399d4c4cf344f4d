"""The camera renderer: a process beside the bridge that draws the simulated cameras.

It builds the same scene as the MuJoCo follower, follows `sim/state` (the task's seed and
the physics qpos) and renders each camera at its configured rate with MuJoCo's offscreen
renderer (EGL on the CPU here; no shadows, no multisampling), publishing `camera/<name>`
and, for an RGB-D camera, `camera/<name>/depth`. Each frame carries the capture stamp of
the physics state it shows. Rendering here keeps the bridge's control loop free of it.
"""

from __future__ import annotations

import os
import time

import modpack.sim.physics  # noqa: F401  (chooses the OpenGL backend before mujoco is imported)

import mujoco
import numpy as np

from modpack.bus import keys
from modpack.bus.messages import CameraFrame, DepthFrame, SimState
from modpack.robots.model import RobotModel
from modpack.runtime.process import LoopProcess, set_background_policy
from modpack.sim.physics.follower import build_task
from modpack.sim.physics.offscreen import OffscreenRenderer
from modpack.sim.physics.scene import DEPTH_MAX_MM, SimScene

# Mesa's software rasteriser (llvmpipe) otherwise starts a drawing thread per core, at the
# priority of the process that made the context: those would compete with the bridge.
# Drawn on the renderer's own (background) thread instead.
os.environ.setdefault("LP_NUM_THREADS", "0")


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (float) to uint16 millimetres; beyond the sensor's range reads 0 (no return)."""
    mm = np.rint(depth_m * 1000.0)
    mm[(mm <= 0) | (mm > DEPTH_MAX_MM) | ~np.isfinite(mm)] = 0
    return mm.astype(np.uint16)


# The renderer draws at SCHED_IDLE while its frames come on time: only CPU time nothing else
# wants, so it never delays the bridge. On a host with no idle time (a CPU-bound job beside the
# whole stack) SCHED_IDLE alone drew no frame at all: deploy halted on a stale camera and the
# renderer missed its stop budget. So it starts at SCHED_BATCH (a fair share that still never
# preempts a waking control loop: the first frames also start the GL context), goes idle once
# frames come on time, and takes the fair share again while a due frame waits too long. But a
# starved thread at SCHED_IDLE gets no CPU to notice it is starved: frames stopped for up to 5 s
# in a loaded test run. So the runtime's watcher (runtime/idle_rescue.py) moves it to the fair
# share when its loop stops beating; each time it was starved, it keeps the fair share twice as
# long before it tries idle again.
STARVED_AFTER_S = 0.5  # s a due frame may wait before the renderer takes a fair share
FAIR_SHARE_MIN_S = 2.0  # s it keeps the fair share the first time, doubled per starvation
FAIR_SHARE_MAX_S = 60.0  # s, the longest it keeps the fair share before it tries idle again
IDLE_POLICY = "idle"


class CameraRenderer(LoopProcess):
    kind = "renderer"
    background = True  # bulk work: a waking control loop preempts it (runtime/process.py)
    background_policy = "batch"  # from setup on; IDLE_POLICY while frames come on time (see above)

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.cameras = dict(cfg.robot.cameras)
        self.rate_hz = max(float(c.rate_hz) for c in self.cameras.values())
        self.frames = 0
        self.render_ms = 0.0
        self.fair_share_since: float | None = None  # monotonic s: drawing at SCHED_BATCH since (None: idle)
        self.fair_share_times = 0  # how often starvation moved it there

    def setup(self) -> None:
        task = build_task(self.cfg.get("task"))
        self.scene = SimScene(self.cfg.robot, RobotModel(self.cfg.robot), task)
        self.task = task
        self.seed: tuple[int, str] | None = None  # (seed, split) of the episode drawn
        self.renderers: dict[tuple[int, int], OffscreenRenderer] = {}
        for c in self.cameras.values():
            size = (int(c.height), int(c.width))
            if size not in self.renderers:
                self.renderers[size] = OffscreenRenderer(self.scene.m, *size)
        self.periods = {name: 1.0 / float(c.rate_hz) for name, c in self.cameras.items()}
        self.next_frame = {name: 0.0 for name in self.cameras}
        self.fair_share_since = time.monotonic()  # the runtime starts it at background_policy ("batch")
        self.state_sub = self.bus.subscribe(keys.SIM_STATE, SimState)
        self.rgb_pubs = {name: self.bus.publisher(keys.camera_stream(name), CameraFrame) for name in self.cameras}
        self.depth_pubs = {name: self.bus.publisher(keys.depth_stream(name), DepthFrame)
                           for name, c in self.cameras.items() if c.depth}
        self._last_stamp = None

    def _apply(self, state: SimState) -> None:
        scene = self.scene
        if (state.seed, state.split) != self.seed:
            if self.task is not None:
                self.task.reset(scene, state.seed, state.split)  # colours and fixed placements of this episode
            self.seed = (state.seed, state.split)
        d = scene.d
        d.qpos[:] = state.qpos
        if scene.m.nmocap and len(state.mocap):
            d.mocap_pos[:] = state.mocap[:, :3]
            d.mocap_quat[:] = state.mocap[:, 3:]
        mujoco.mj_kinematics(scene.m, d)
        mujoco.mj_camlight(scene.m, d)

    def step(self, now: float) -> None:
        state = self.state_sub.latest
        if state is None or state.qpos.shape != (self.scene.m.nq,):
            return
        due = [n for n, t in self.next_frame.items() if now >= t]
        if not due:
            return
        drawn_before = [self.next_frame[n] for n in due if self.next_frame[n] > 0.0]  # 0: its first frame
        if drawn_before:
            self._keep_a_share(now, now - min(drawn_before), self._rescued())
        if state.stamp != self._last_stamp:
            self._apply(state)
            self._last_stamp = state.stamp
        for name in due:
            self.next_frame[name] = max(self.next_frame[name] + self.periods[name], now)
            c = self.cameras[name]
            t0 = time.perf_counter()
            image, depth = self.renderers[(int(c.height), int(c.width))].render(
                self.scene.d, self.scene.cameras[name], depth=name in self.depth_pubs)
            self.rgb_pubs[name].put(CameraFrame(capture_stamp=state.stamp, image=image))
            if depth is not None:
                self.depth_pubs[name].put(DepthFrame(capture_stamp=state.stamp, depth=depth_to_mm(depth)))
            self.frames += 1
            self.render_ms += 1000 * (time.perf_counter() - t0)

    def _keep_a_share(self, now: float, late: float, rescued: bool = False) -> None:
        """SCHED_BATCH while frames are starved (`late`: s the oldest due frame waited; `rescued`:
        the watcher already moved it there), SCHED_IDLE once they come on time after the fair
        share's hold (FAIR_SHARE_MIN_S, doubled per starvation up to FAIR_SHARE_MAX_S)."""
        if self.fair_share_since is None:
            if late > STARVED_AFTER_S or rescued:
                if not rescued:
                    set_background_policy("batch")
                self.fair_share_since = now
                self.fair_share_times += 1
        elif late < min(self.periods.values()) and now - self.fair_share_since > self._hold():
            set_background_policy(IDLE_POLICY)
            self.fair_share_since = None

    def _hold(self) -> float:
        return min(FAIR_SHARE_MAX_S, FAIR_SHARE_MIN_S * 2.0 ** max(0, self.fair_share_times - 1))

    def _rescued(self) -> bool:
        """Idle by its own choice, but the watcher moved it to the fair share (it was starved)."""
        if self.fair_share_since is not None:
            return False
        try:
            return os.sched_getscheduler(0) != os.SCHED_IDLE
        except (OSError, AttributeError):
            return False

    def status(self) -> str:
        if self.seed is None:
            return "waiting for sim/state"
        mean = self.render_ms / self.frames if self.frames else 0.0
        starved = f"; starved {self.fair_share_times}x, drawn at a fair share then" if self.fair_share_times else ""
        return f"{self.frames} frames, {mean:.1f} ms each{starved}"

    def teardown(self) -> None:
        for r in self.renderers.values():
            r.close()
