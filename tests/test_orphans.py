"""No worker outlives its supervisor: SIGKILL the supervisor during start-up or the run, and
every worker it started is gone soon after (the parent-death signal, then a watchdog)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import wait_for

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


@pytest.mark.parametrize("seed", range(3))
def test_sigkill_of_the_supervisor_leaves_no_worker(seed, tmp_path):
    rng = random.Random(seed)
    cmd = [sys.executable, "-m", "modpack.cli.main", "record", "robot=arx5", "operator=scripted", "task=cloth",
           f"record.root={tmp_path}", "dashboard=false", "episodes=5", "duration=5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen: set[int] = set()
    # kill after the n-th worker has started (start-up), or once all five run (mid-episode)
    wanted = rng.choice([1, 2, 3, 5])

    def started() -> bool:
        seen.update(_workers_of(proc.pid))
        return len(seen) >= wanted

    assert wait_for(started, 120)
    time.sleep(rng.uniform(0.0, 1.5))
    seen |= _workers_of(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert seen
    assert wait_for(lambda: not _alive(seen), 40), f"workers outlived the supervisor: {_alive(seen)}"
