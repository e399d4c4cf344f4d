"""The simulated cameras' renderer draws at SCHED_IDLE while its frames come on time, and at a
fair share (SCHED_BATCH) from its start and while a host with no idle time starves its frames:
under `make test-loaded` (a CPU-bound job beside two test workers) SCHED_IDLE alone drew no
frame at all, and deploy halted on a stale camera. A starved thread at SCHED_IDLE cannot notice
it is starved: the runtime's watcher (runtime/idle_rescue.py) moves it to the fair share; with
every core busy, frames then keep coming (without the watcher, gaps of 1.7 to 2.2 s)."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time

import pytest

from modpack.bus import keys
from modpack.bus.messages import CameraFrame
from modpack.config import compose
from modpack.runtime.idle_rescue import IdleRescue
from modpack.runtime.plan import plan_teleop
from modpack.runtime.supervisor import Supervisor
from modpack.sim.physics import renderer as renderer_module
from modpack.sim.physics.renderer import FAIR_SHARE_MAX_S, FAIR_SHARE_MIN_S, STARVED_AFTER_S, CameraRenderer
from tests.conftest import free_port


def _renderer(monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(renderer_module, "set_background_policy", calls.append)
    r = CameraRenderer.__new__(CameraRenderer)  # no scene: only the scheduling rule
    r.periods = {"head": 1 / 30, "left_wrist": 1 / 30}
    r.fair_share_since, r.fair_share_times = None, 0  # idle
    return r, calls


def test_it_starts_at_a_fair_share_and_goes_idle_once_frames_come_on_time(monkeypatch):
    assert CameraRenderer.background_policy == "batch"  # what the runtime sets after setup
    r, calls = _renderer(monkeypatch)
    r.fair_share_since = 100.0  # as setup leaves it
    r._keep_a_share(100.5, 0.001)
    assert calls == []
    r._keep_a_share(100.0 + FAIR_SHARE_MIN_S + 0.1, 0.001)
    assert calls == ["idle"] and r.fair_share_times == 0


def test_frames_on_time_or_a_little_late_keep_idle(monkeypatch):
    r, calls = _renderer(monkeypatch)
    for k in range(100):
        r._keep_a_share(k * 0.04, 0.01 + 0.004 * (k % 10))  # behind by up to 0.05 s: idle time exists
    assert calls == [] and r.fair_share_times == 0


def test_a_starved_frame_takes_a_fair_share_until_frames_come_on_time(monkeypatch):
    r, calls = _renderer(monkeypatch)
    r._keep_a_share(10.0, STARVED_AFTER_S + 0.1)
    assert calls == ["batch"] and r.fair_share_times == 1
    r._keep_a_share(10.5, 0.001)  # on time, but not yet FAIR_SHARE_MIN_S at the fair share
    r._keep_a_share(10.0 + FAIR_SHARE_MIN_S + 0.1, 0.2)  # long enough, but still late
    assert calls == ["batch"]
    r._keep_a_share(10.0 + FAIR_SHARE_MIN_S + 0.2, 0.001)
    assert calls == ["batch", "idle"] and r.fair_share_since is None
    r._keep_a_share(20.0, STARVED_AFTER_S + 1.0)  # starved again: it keeps the share twice as long
    assert calls == ["batch", "idle", "batch"] and r.fair_share_times == 2
    r._keep_a_share(20.0 + FAIR_SHARE_MIN_S + 0.1, 0.001)
    assert calls == ["batch", "idle", "batch"]
    r._keep_a_share(20.0 + 2 * FAIR_SHARE_MIN_S + 0.1, 0.001)
    assert calls == ["batch", "idle", "batch", "idle"]


def test_a_rescue_by_the_watcher_counts_as_a_starvation_and_the_hold_is_bounded(monkeypatch):
    r, calls = _renderer(monkeypatch)
    for k in range(20):
        r._keep_a_share(1000.0 * k, 0.001, rescued=True)  # the watcher moved it: no move of its own
        assert r.fair_share_since == 1000.0 * k and calls == ["idle"] * k
        r._keep_a_share(1000.0 * k + FAIR_SHARE_MAX_S + 0.1, 0.001)
    assert r.fair_share_times == 20 and r._hold() == FAIR_SHARE_MAX_S


def test_the_watcher_moves_a_thread_that_stops_beating_out_of_sched_idle():
    seen: dict = {}

    def worker() -> None:  # the class is per thread: the test's own stays as it is
        rescue = IdleRescue(starved_after=0.2)
        seen["own group"] = os.getpgid(rescue._proc.pid) != os.getpgid(0)  # the run's Ctrl-C is not for it
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:  # beating: left alone
                rescue.beat()
                time.sleep(0.02)
            seen["beating"] = os.sched_getscheduler(0)
            end = time.monotonic() + 10.0
            while time.monotonic() < end and os.sched_getscheduler(0) == os.SCHED_IDLE:
                time.sleep(0.05)  # silent, as a starved thread is
            seen["silent"] = os.sched_getscheduler(0)
        finally:
            rescue.close()
            seen["watcher"] = rescue._proc.poll()

    t = threading.Thread(target=worker)
    t.start()
    t.join(30)
    assert seen == {"own group": True, "beating": os.SCHED_IDLE, "silent": os.SCHED_BATCH, "watcher": 0}


def test_once_stopping_a_worker_stays_in_the_normal_class(monkeypatch):
    """A renderer step that runs after the stop signal's handler (which moved the thread back to
    SCHED_OTHER) must not put it back at SCHED_IDLE: the teardown would starve on a busy host."""
    import os
    import threading

    from modpack.runtime import process

    monkeypatch.setattr(process, "_stopping", False)
    seen: dict = {}

    def worker() -> None:  # a thread of its own: the class is per thread, the test's stays as it is
        process.set_background_policy("idle")
        seen["before"] = os.sched_getscheduler(0)
        flag = process._StopFlag()  # the stop signal's handler, as the worker installs it
        flag.yielding = True
        flag(None, None)
        process.set_background_policy("idle")  # a late step's move
        seen["after"] = os.sched_getscheduler(0)

    t = threading.Thread(target=worker)
    t.start()
    t.join(10)
    assert seen == {"before": os.SCHED_IDLE, "after": os.SCHED_OTHER}


SMALL = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
         for k, v in (("width", 64), ("height", 48), ("rate_hz", 15))]
SATURATED_S = 8.0  # s of frames watched with every core busy
MAX_GAP_S = 1.0  # s between two head-camera frames (15 Hz: 0.067 s): 0.36-0.44 s measured, 1.7-2.2 s without the watcher


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


@pytest.mark.slow
def test_frames_keep_coming_with_every_core_busy(hermetic_home):
    cfg = compose(["robot=arx5", "robot.bridge.backend=mujoco", "task=cloth", "operator=scripted",
                   "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", *SMALL])
    specs = [s for s in plan_teleop(cfg) if s.name in ("bridge", "renderer")]
    arrivals: list[float] = []
    state: dict = {}
    spinners = []

    def on_tick(sup: Supervisor) -> None:
        if sup.bus is None:
            return
        if "sub" not in state:
            state["sub"] = sup.bus.subscribe(keys.camera_stream("head"), CameraFrame,
                                             lambda m: arrivals.append(time.monotonic()))
        if sup.phase != "running" or len(arrivals) < 15:
            return  # started and drawing (a loaded start-up is not what this test measures)
        if "busy_from" not in state:
            state["busy_from"] = time.monotonic()
            for _ in range(2 * (os.cpu_count() or 1)):
                p = multiprocessing.get_context("spawn").Process(target=_spin, args=(SATURATED_S + 30.0,), daemon=True)
                p.start()
                spinners.append(p)
            state["spinning_from"] = time.monotonic()  # the spawns themselves took a while
        elif time.monotonic() - state["spinning_from"] > SATURATED_S:
            for p in spinners:
                p.kill()
            state["busy_until"] = time.monotonic()
            sup.request_stop("test done")

    try:
        report = Supervisor(cfg, specs, on_tick=on_tick).run(duration=120.0)
    finally:
        for p in spinners:
            p.kill()
    assert report.stopped_by == "test done", report.failures
    busy = [t for t in arrivals if state["spinning_from"] <= t <= state["busy_until"]]
    edges = [state["spinning_from"], *busy, state["busy_until"]]
    gaps = [b - a for a, b in zip(edges, edges[1:])]
    assert max(gaps) < MAX_GAP_S, f"a {max(gaps):.2f} s gap between frames with every core busy ({len(busy)} frames)"
