"""No worker outlives its supervisor: SIGKILL the supervisor at 20 seeded points of start-up,
the run or shutdown, and every worker it started is gone soon after (the parent-death signal,
then a watchdog). Issue 16: a kill during start-up left a worker blocked for 85 s."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import free_port, tcp_listening, wait_for

pytestmark = pytest.mark.slow


def _workers_of(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                comm = (entry / "comm").read_text().strip()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid and comm.startswith("mp-"):
                found.add(int(entry.name))
    return found


def _alive(pids: set[int]) -> set[int]:
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


TRIALS = 20
RECORD = ["record", "task=cloth", "episodes=5", "duration=5"]  # + the recorder's writers and main recorder
TELEOP = ["teleop", "duration=3"]  # bridge and scripted operator: a short run that ends by itself


def _plan(seed: int) -> tuple[list[str], str, float]:
    """(stage, phase, delay): kill the supervisor `delay` s into start-up (after its first worker
    appears: imports, then setups one by one), into the run, or into the shutdown that SIGINT
    starts. Each trial draws its stage too: teleop (bridge, scripted operator) or record (and
    the recorder's writers and main recorder: five workers)."""
    rng = random.Random(seed)
    stage = RECORD if rng.random() < 0.25 else TELEOP  # a quarter on the (slower) recording stack
    phase = rng.choice(["start-up", "start-up", "run", "shutdown"])
    return stage, phase, rng.uniform(0.0, {"start-up": 6.0, "run": 2.0, "shutdown": 1.0}[phase])


def test_the_seeded_points_cover_every_phase_and_stage():
    plans = [_plan(seed) for seed in range(TRIALS)]
    assert {phase for _, phase, _ in plans} == {"start-up", "run", "shutdown"}
    assert {stage[0] for stage, _, _ in plans} == {"record", "teleop"}


@pytest.mark.parametrize("seed", range(TRIALS))
def test_sigkill_of_the_supervisor_leaves_no_worker(seed, tmp_path):
    stage, phase, delay = _plan(seed)
    port = free_port()
    cmd = [sys.executable, "-m", "modpack.cli.main", *stage, "robot=arx5", "operator=scripted",
           f"record.root={tmp_path}", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{port}]"]
    stderr = tmp_path / "stderr.txt"
    with stderr.open("wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    seen: set[int] = set()

    def workers() -> set[int]:
        seen.update(_workers_of(proc.pid))
        return seen

    def ended() -> str:  # a supervisor that exited before the kill: why (its last lines)
        return "" if proc.poll() is None else f"; it exited {proc.returncode}: {stderr.read_text()[-600:]}"

    try:
        if phase == "start-up":
            assert wait_for(lambda: workers() or proc.poll() is not None, 120) and seen, "no worker started" + ended()
        else:
            assert wait_for(lambda: proc.poll() is not None or _running(port, 5 if stage is RECORD else 2), 120) \
                and proc.poll() is None, "the stack never ran" + ended()
            workers()
            if phase == "shutdown":
                os.kill(proc.pid, signal.SIGINT)
        until = time.monotonic() + delay
        while time.monotonic() < until:
            workers()
            time.sleep(0.02)
        workers()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert seen
    assert wait_for(lambda: not _alive(seen), 40), f"workers outlived the supervisor ({phase} + {delay:.2f} s): {_alive(seen)}"


def _running(port: int, processes: int) -> bool:
    """Every process runs its loop: each has published its stats (a loop publishes them once
    it is set up), heard by a probe on the supervisor's bus."""
    from modpack.bus import Bus, BusSettings
    from modpack.bus.keys import STATS_PREFIX
    from modpack.bus.messages import ProcessStats

    if not wait_for(lambda: tcp_listening(port), 60):
        return False
    heard: set[str] = set()
    settings = BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    with Bus(settings, "probe") as bus:
        bus.subscribe(f"{STATS_PREFIX}/*", ProcessStats, lambda m: heard.add(m.process))
        return wait_for(lambda: len(heard) >= processes, 120)
