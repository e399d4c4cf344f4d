"""`modpack bench leader` end to end (one short run on the emulated bus) and its bad options."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest


def _bench(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "modpack.cli.main", "bench", "leader", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_bench_leader_prints_every_case_and_what_it_ran_under():
    proc = _bench("--seconds", "1", "--arms", "1", "--wake-latency-us", "-1")
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("│")]
    assert [r.split("│")[1].strip() for r in rows] == ["500", "500", "1000", "1000"]
    assert all(int(r.split("│")[3]) > 0 for r in rows)  # ticks/s: the loop ran (how fast: the bench's figure)
    late, after = (int(rows[1].split("│")[k]) for k in (13, 14))
    assert 0 <= after <= late  # late wakes after a stretched tick are some of the late wakes
    assert "late wakes: ticks that woke over a quarter period late" in proc.stdout
    assert "no wake-up latency request" in proc.stdout
    assert "the servos read with Fast Sync Read" in proc.stdout
    assert "host stalls (a thread that never sleeps" in proc.stdout
    assert "real servos at 4 Mbit/s: 153 bytes a tick" in proc.stdout  # 7 servos, Fast Sync Read
    # the tick with Return Delay Time as the driver sets it and as the factory ships it, one run
    text = " ".join(proc.stdout.split())  # rich wraps long lines
    m = re.search(r"Return Delay Time \(500 Hz, no busy process, (.+?)\): tick p50 ([\d.]+) ms \(sync read "
                  r"([\d.]+) ms\) with 0, as the driver sets it; ([\d.]+) ms \(sync read ([\d.]+) ms, .*?with the "
                  r"factory's 250 \(500 us before each status packet\); on real servos it adds ([\d.]+) ms a tick", text)
    assert m, proc.stdout
    read, (tick0, read0, tick250, read250, added) = m.group(1), map(float, m.groups()[1:])
    assert added == (0.5 if read.endswith("Fast Sync Read") else 3.5)  # once, or once per servo (7)
    # both cases were measured; how far apart they are is the bench's figure, not this test's
    # (a loaded host blurs a 1 s case's median by more than the 0.5 ms): the emulator's wait
    # is tested in test_emulator_physics.py
    assert min(tick0, read0, tick250, read250) > 0, (tick0, read0, tick250, read250)


@pytest.mark.parametrize("args,message", [
    (["--sync-read", "quick"], "bench leader: --sync-read must be auto, fast or plain, not 'quick'"),
    (["--slice-us", "50"], "bench leader: --slice-us must be at least 100"),
])
def test_bad_options_are_one_line(args, message):
    proc = _bench(*args, timeout=60)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
