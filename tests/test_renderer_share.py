"""The simulated cameras' renderer draws at SCHED_IDLE while its frames come on time, and at a
fair share (SCHED_BATCH) from its start and while a host with no idle time starves its frames:
under `make test-loaded` (a CPU-bound job beside two test workers) SCHED_IDLE alone drew no
frame at all, and deploy halted on a stale camera."""

from __future__ import annotations

from modpack.sim.physics import renderer as renderer_module
from modpack.sim.physics.renderer import FAIR_SHARE_MIN_S, STARVED_AFTER_S, CameraRenderer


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
    r._keep_a_share(20.0, STARVED_AFTER_S + 1.0)  # starved again
    assert calls == ["batch", "idle", "batch"] and r.fair_share_times == 2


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
