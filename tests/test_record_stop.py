"""A stop (Ctrl-C, the end of the run) waits for the recorder's writers while they write what
they hold, however long a loaded host makes that, and the episode is committed whole.

Found under the full simulated stack on two cores: the state writer had a backlog of seconds
at Ctrl-C, its close took longer than its stop grace (`record.close_timeout` + 5 s), and the
supervisor killed it: "writer-state did not stop within 15 s and was killed", the episode
left uncommitted. Besides, the writer stopped its status reports when its teardown began,
so the recorder heard no progress from it and gave up after `record.close_timeout`."""

from __future__ import annotations

import time

import pytest

from modpack.config import compose
from modpack.recording import layout, synthetic
from modpack.recording.plan import recorder_specs
from modpack.runtime.supervisor import ProcessSpec, Supervisor

LOAD = {"cameras": 0, "depth": 0, "joints": 1, "wrenches": 0, "joint_hz": 500.0}
RECORD_FOR = 3.0  # s of the episode before the stop


@pytest.mark.slow
def test_a_stop_waits_for_a_writer_that_still_writes_and_commits_the_episode(tmp_path):
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}", "record.settle_time=0.2", "episodes=1",
                   "duration=120", "record.close_timeout=3", "bus.listen=[tcp/127.0.0.1:0]", "bus.ready_timeout=60",
                   "dashboard=false"])
    specs = recorder_specs(cfg, synthetic.streams(LOAD))
    for spec in specs:
        if spec.name.startswith("writer"):
            spec.target, spec.options["write_s"] = "tests.procs:SlowStoppingWriter", 2.0  # s, under close_timeout; a block is one write
    grace = specs[0].stop_grace
    episode = tmp_path / "cloth" / "episode_000001"
    seen: dict = {}

    def stop_mid_episode(sup: Supervisor) -> None:
        if episode.is_dir() and sup.phase == "running":
            seen.setdefault("recording", time.monotonic())
            if time.monotonic() - seen["recording"] > RECORD_FOR:
                sup.request_stop("Ctrl-C")
        if sup.phase == "stopping":
            seen.setdefault("stopping", time.monotonic())

    specs.insert(0, ProcessSpec("source", "modpack.recording.synthetic:SyntheticStreams", LOAD))
    report = Supervisor(cfg, specs, on_tick=stop_mid_episode).run(duration=120)
    stop_took = time.monotonic() - seen["stopping"]
    assert report.ok, report.failures
    assert stop_took > grace, f"the stop took {stop_took:.1f} s: the writer was never slower than its grace"
    assert layout.is_committed(episode)
    rows = layout.read_commit(episode)["rows"]["state/arm0"]
    assert rows >= 0.8 * RECORD_FOR * 500, rows
