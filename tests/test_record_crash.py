"""The recorder's contract under SIGKILL: kill one recorder process (a writer or the main
recorder) at a seeded random point of an episode, then check that only the killed writer's
last flush interval is missing, every other stream ran to the end, the earlier episode is
untouched, and that recovery (or discard) of the cut episode works.

The streams come from the recorder's load generator (recording/synthetic.py) over the real
bus, under the real supervisor, so a trial costs seconds; tests/test_record_e2e.py records the
whole teleoperation stack."""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from modpack.config import compose
from modpack.datasets.check import check_episode
from modpack.datasets.reader import Dataset
from modpack.recording import layout, recovery, synthetic
from modpack.recording.plan import recorder_specs
from modpack.runtime.supervisor import ProcessSpec, Supervisor
from tests.conftest import wait_for

pytestmark = pytest.mark.slow

TRIALS = 20
FLUSH = 1.0  # s, record.flush_interval in these runs (the default)
EPISODE = 4.0  # s, each episode's duration
# A writer flushes once FLUSH has passed since its last flush, between two 20 ms ticks, and a
# flush in progress when the kill lands is lost with it: the bound is FLUSH plus how long that
# writer's flushes take (a loaded machine makes them slow; the longest it made in the first
# episode, twice over for the variation between flushes) plus ticks that ran late: a loaded
# machine holds a writer back as it holds a survivor's receiving thread (SURVIVOR_GAP below).
# With 0.2 s, `make test-loaded` once failed seed 14 by 0.03 s (1.56 s lost against 1.53).
TICK_SLACK = 0.5  # s
# A surviving writer keeps what it received until the run stopped (the supervisor notices the
# kill within its 0.1 s poll); a loaded machine can hold its receiving thread back for a few
# hundred ms. Half a flush interval: a survivor that lost its unflushed rows would lose up to
# FLUSH, so over the trials that would show.
SURVIVOR_GAP = 0.5 * FLUSH
# How long the killing thread may be held past its time before the episode ends without it (on
# `make test`'s two workers a margin of 0.4 s was not enough: seed 3's kill came after the commit).
KILL_MARGIN = 1.5  # s
# A trial whose kill still came after the episode's commit tested nothing: it runs again.
ATTEMPTS = 2
TARGETS = ("writer-state", "writer-cam0", "recorder")
SOURCE = {"cameras": 2, "depth": 1, "joints": 2, "wrenches": 1, "width": 96, "height": 64}


def _digest(ep) -> str:
    h = hashlib.sha256()
    for stream in ep.streams:
        for name, values in sorted(ep.read(stream).items()):
            h.update(stream.encode() + name.encode() + np.ascontiguousarray(values).tobytes())
    return h.hexdigest()


def _writer_of(stream: str) -> str:
    return "writer-cam0" if stream.startswith("camera/") else "writer-state"


def _plan(seed: int) -> tuple[str, float]:
    rng = random.Random(seed)
    # which process, and when: s into the second episode, at least KILL_MARGIN before its end
    return rng.choice(TARGETS), rng.uniform(0.05, EPISODE - KILL_MARGIN)


def _run_and_kill(seed: int, root) -> tuple[float, object, str, bool]:
    """(when the kill landed, the run's report, the first episode's digest, whether the kill came
    too late: after the second episode's commit)"""
    target, delay = _plan(seed)
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={root}", f"record.flush_interval={FLUSH}",
                   "record.settle_time=0.2", "episodes=3", f"duration={EPISODE}", "bus.listen=[tcp/127.0.0.1:0]",
                   # A SIGKILLed process leaves what it wrote in the page cache: fsync guards
                   # against the machine dying, not a process, and on a shared disk it makes each
                   # flush take hundreds of ms, which this contract is not about.
                   "record.fsync=false"])
    specs = [ProcessSpec("source", "modpack.recording.synthetic:SyntheticStreams", SOURCE)]
    specs += recorder_specs(cfg, synthetic.streams(SOURCE))
    sup = Supervisor(cfg, specs)
    ds_path = root / "cloth"
    out: dict = {}

    def kill() -> None:
        first, second = ds_path / "episode_000001", ds_path / "episode_000002"
        if not wait_for(lambda: layout.is_committed(first) or sup.phase == "stopping", 120):
            return
        if sup.phase == "stopping":
            return
        # The first episode's digest, taken as soon as it is committed: reading it takes time on
        # a loaded machine, and taken after the second episode opened (as it was) it pushed the
        # kill past that episode's end (seed 8 under `make test`'s two workers: the second
        # episode was committed before the kill).
        out["before"] = _digest(Dataset(ds_path).episode("1"))

        def started():
            try:
                return layout.episode_attrs(second).get("started_monotonic") if second.is_dir() else None
            except layout.LayoutError:  # being created
                return None

        if not wait_for(lambda: started() is not None or sup.phase == "stopping", 120) or sup.phase == "stopping":
            return
        # the kill comes `delay` s into the second episode, by the recorder's own start stamp
        # (CLOCK_MONOTONIC is the machine's: the same clock in every process)
        time.sleep(max(0.0, float(started()) + delay - time.monotonic()))
        pid = sup.processes[target].pid
        out["killed_at"] = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        out["late"] = layout.is_committed(second)  # the host held this thread past the episode's end

    killer = threading.Thread(target=kill, daemon=True)
    killer.start()
    report = sup.run(duration=120)
    killer.join(5)
    assert "killed_at" in out, [f.reason for f in report.failures]
    return out["killed_at"], report, out["before"], out["late"]


@pytest.mark.parametrize("seed", range(TRIALS))
def test_sigkill_of_a_recorder_process_loses_at_most_one_flush(seed, tmp_path):
    target, _ = _plan(seed)
    for attempt in range(ATTEMPTS):
        root = tmp_path / f"attempt{attempt}"
        killed_at, report, before, late = _run_and_kill(seed, root)
        if not late:
            break
        print(f"seed {seed}: the kill came after the second episode was committed (a void trial): again")
    assert not late, f"the kill came after the second episode was committed {ATTEMPTS} times: the trial tested nothing"
    assert [(f.process, f.reason) for f in report.failures] == [(target, "killed by SIGKILL")]
    ds_path = root / "cloth"
    ds = Dataset(ds_path)
    first = ds.episode("1")
    assert first.committed and check_episode(first).ok and _digest(first) == before  # untouched
    second = ds.episode("2")
    assert not second.committed  # a dead writer's (or recorder's) episode waits for recovery
    assert recovery.uncommitted(ds_path) == [second.path]
    flush_time = {w: sum(first.health(st).get("flush_max_s", 0.0) for st in first.streams if _writer_of(st) == w)
                  for w in ("writer-state", "writer-cam0")}
    if seed % 2:
        recovery.discard(second.path)
        assert layout.episode_names(ds_path) == ["episode_000001"]
        assert _digest(Dataset(ds_path).episode("1")) == before
        return
    summary = recovery.recover(second.path)
    second = Dataset(ds_path).episode("2")
    assert second.committed and second.recovered and check_episode(second).ok
    losses = {}
    for stream in [s.name for s in synthetic.streams(SOURCE)]:
        if stream in second.streams and second.rows(stream):  # arrays appear at a writer's first flush
            data = second.read(stream, ["seq", "recv"])
            assert np.all(np.diff(data["seq"]) > 0), stream
            assert summary["rows"][stream] == len(data["seq"])
            last = float(data["recv"][-1])
        else:
            last = float(second.attrs["started_monotonic"])
        losses[stream] = lost = killed_at - last  # s of arrivals before the kill the episode lacks
        if target != "recorder" and _writer_of(stream) == target:
            assert lost <= FLUSH + 2 * flush_time[target] + TICK_SLACK, (stream, lost, flush_time[target])
        else:
            # this writer closed its streams after the kill, with what it had received
            assert lost <= SURVIVOR_GAP, (stream, lost)
    print(f"seed {seed}: killed {target} (its longest flush {flush_time.get(target, 0.0):.3f} s); s lost per stream: "
          + ", ".join(f"{s} {v:.3f}" for s, v in sorted(losses.items())))


def test_the_seeded_trials_kill_every_kind_of_recorder_process():
    assert {_plan(seed)[0] for seed in range(TRIALS)} == set(TARGETS)
    assert {seed % 2 for seed in range(TRIALS)} == {0, 1}  # recovery and discard both run


def test_record_refuses_to_start_over_an_uncommitted_episode(tmp_path):
    ds = tmp_path / "cloth"
    layout.open_dataset(ds, "cloth")
    layout.create_episode(ds, "episode_000001", {})
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "record", "robot=arx5", "operator=scripted",
                           "task=cloth", f"record.root={tmp_path}", "dashboard=false"],
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert "episode_000001" in proc.stderr and "--recover" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "data", "check", "cloth", "--root", str(tmp_path),
                           "--discard"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "discarded episode_000001" in proc.stdout, proc.stdout + proc.stderr
    assert layout.episode_names(ds) == []
