"""The realtime requests of control loops (runtime/realtime.py): the CPU wake-up latency (what
it writes, that it is withdrawn on close), the scheduler slice (granted and given back), that a
refusal is one line and not an error, and that the worker makes both for a realtime loop exactly
while that loop runs (real processes, the kernel's own answers)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import threading

import pytest

from modpack.config import compose
from modpack.runtime import realtime as rt
from modpack.runtime.process import LoopProcess, _realtime_note
from modpack.runtime.realtime import Realtime, WakeLatency
from modpack.runtime.supervisor import ProcessSpec, Supervisor
from tests.realtime_probe import effective_latency_us, readable

slices = pytest.mark.skipif(rt.request_slice(200) is not None, reason="this kernel takes no slice request")
rt.reset_slice()


def test_writes_the_request_as_a_native_s32_and_closes_on_exit(tmp_path):
    device = tmp_path / "qos"
    device.write_bytes(b"")
    with WakeLatency(25, device=str(device)) as wake:
        assert wake.held and wake.refused is None
        assert "held at 25 us" in wake.describe()
    assert not wake.held
    assert struct.unpack("=i", device.read_bytes()) == (25,)
    wake.close()  # twice is fine


def test_no_request_opens_nothing(tmp_path):
    wake = WakeLatency(None, device=str(tmp_path / "absent")).open()
    assert not wake.held and wake.refused is None
    assert wake.describe() == "no wake-up latency request"
    requests = Realtime(None, None).open()
    assert not requests.refused
    assert requests.describe() == "no wake-up latency request; no slice request"


def test_a_refused_request_says_why_and_the_loop_note_shows_it(tmp_path):
    requests = Realtime(0, None)
    requests.wake = WakeLatency(0, device=str(tmp_path / "absent"))
    requests.open()
    assert requests.refused
    assert "No such file" in requests.wake.refused
    loop = LoopProcess.__new__(LoopProcess)
    loop.realtime_requests = requests
    assert _realtime_note(loop).startswith("; CPU wake-up latency not held (")
    loop.realtime_requests = Realtime(None, None).open()
    assert _realtime_note(loop) == ""  # nothing refused: nothing to say


def test_bad_values_are_refused():
    with pytest.raises(ValueError):
        WakeLatency(-1).open()
    with pytest.raises(ValueError):
        rt.request_slice(0)


def _quiet_qos(below: int) -> int:
    """The latency in force now; skips the test when another process holds `below` or less,
    since what this test asks would then change nothing it could see."""
    before = effective_latency_us()
    if before <= below:
        pytest.skip(f"another process holds a wake-up latency of {before} us")
    return before


@pytest.mark.skipif(not readable(), reason="the PM QoS device needs root here")
def test_wake_latency_is_in_force_while_held_and_withdrawn_after():
    before = _quiet_qos(3)
    with WakeLatency(3):
        assert effective_latency_us() == 3
    assert effective_latency_us() == before


@slices
def test_slice_is_granted_to_this_thread_and_given_back():
    before = rt.thread_slice_us()  # the kernel's own
    assert before != 150
    with Realtime(None, 150) as requests:
        assert not requests.refused
        assert rt.thread_slice_us() == 150
        assert "150 us scheduler slice" in requests.describe()
    assert rt.thread_slice_us() == before


@pytest.mark.slow
@pytest.mark.skipif(not readable(), reason="the PM QoS device needs root here")
@slices
def test_worker_makes_the_configured_requests_while_a_realtime_loop_runs(port):
    before = _quiet_qos(7)
    cfg = compose([f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=20",
                   "realtime.cpu_wake_latency_us=7", "realtime.cpu_slice_us=300", "realtime.cpu_fifo_priority=null"])
    report = Supervisor(cfg, [ProcessSpec("probe", "tests.procs:RealtimeProbe")]).run(duration=1.5)
    assert report.ok, report.failures
    latency, slice_us, policy, _ = report.stats["probe"].status.split("in force ")[-1].split()
    assert float(slice_us) == 300
    assert policy == "OTHER"
    after = effective_latency_us()
    # The PM QoS device is the whole machine's: a realtime loop of the other test worker, started
    # meanwhile, holds 0 us, and the strictest holder is what is in force (a fresh-clone run
    # once saw 0 here). That void trial says nothing of this worker's request; a missing request
    # shows as the value from before (over 7 us), and is a failure.
    if int(latency) < 7 or (after != before and after < 7):
        pytest.skip(f"another process held a stricter wake-up latency during the run ({latency} us, then {after} us)")
    assert int(latency) == 7
    assert after == before  # withdrawn when the loop ended


def _can_take_fifo() -> bool:
    requests = Realtime(None, None, 1).enter_fifo()
    requests.close()
    return requests.fifo_refused is None


fifo = pytest.mark.skipif(not _can_take_fifo(), reason="SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio limit")


def _policy() -> int:
    return os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK


def _in_a_thread(fn):
    """Run fn in a thread of its own (the class is per thread: the test's own stays as it is)."""
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(result=fn()))
    t.start()
    t.join(30)
    return out["result"]


@fifo
def test_fifo_is_held_from_enter_fifo_until_close_and_nothing_started_inherits_it():
    def run():
        requests = Realtime(None, None, 20).open()
        before = _policy()
        requests.enter_fifo()
        held = (_policy(), os.sched_getparam(0).sched_priority, requests.describe())
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, timeout=60).stdout.strip()
        requests.close()
        return before, held, int(child), _policy()

    before, held, child, after = _in_a_thread(run)
    assert before == os.SCHED_OTHER and after == os.SCHED_OTHER
    assert held[:2] == (os.SCHED_FIFO, 20) and "SCHED_FIFO at priority 20" in held[2]
    assert child == os.SCHED_OTHER  # SCHED_RESET_ON_FORK


@pytest.mark.slow
@fifo
def test_only_a_loop_of_real_devices_takes_sched_fifo(port):
    """A control loop of a simulation or an emulator waits on processes of this machine: at
    SCHED_FIFO it would starve them (a recorder's writer held 22 s beside two MuJoCo stacks)."""
    cfg = compose([f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=20", "realtime.cpu_fifo_priority=20",
                   "realtime.cpu_wake_latency_us=null", "realtime.cpu_slice_us=null"])
    report = Supervisor(cfg, [ProcessSpec("real", "tests.procs:RealtimeProbe"),
                              ProcessSpec("simulated", "tests.procs:SimulatedRealtimeProbe")]).run(duration=1.5)
    assert report.ok, report.failures
    seen = {name: report.stats[name].status.split("in force ")[-1].split()[2:4] for name in ("real", "simulated")}
    assert seen["real"] == ["FIFO", "20"], seen
    assert seen["simulated"][0] == "OTHER", seen


@fifo
def test_a_loop_that_keeps_overrunning_gives_fifo_back_and_says_so():
    def run():
        requests = Realtime(None, 150, 20).open().enter_fifo()
        for _ in range(rt.FIFO_GIVE_UP_OVERRUNS - 1):
            requests.tick(True)
        requests.tick(False)  # one on time: the count starts again
        for _ in range(rt.FIFO_GIVE_UP_OVERRUNS - 1):
            requests.tick(True)
        still = _policy()
        requests.tick(True)
        given_back = (_policy(), requests.refused, requests.describe())
        requests.close()
        return still, given_back

    still, (policy, refused, text) = _in_a_thread(run)
    assert still == os.SCHED_FIFO
    assert policy == os.SCHED_OTHER and refused
    assert f"SCHED_FIFO not held (SCHED_FIFO given back after {rt.FIFO_GIVE_UP_OVERRUNS} overruns in a row)" in text


def test_a_refused_fifo_request_is_one_line_and_the_loop_runs(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(rt.os, "sched_setscheduler", refuse)
    requests = Realtime(None, None, 50).open().enter_fifo()
    assert not requests.fifo_held and requests.refused
    assert requests.describe() == ("no wake-up latency request; no slice request; SCHED_FIFO not held "
                                   "(SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio limit)")
    requests.close()
    with pytest.raises(ValueError):
        Realtime(None, None, 99)


@pytest.mark.slow
@fifo
def test_worker_runs_a_realtime_loop_at_fifo_after_its_setup(port):
    cfg = compose([f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=20"])  # the default priority
    report = Supervisor(cfg, [ProcessSpec("probe", "tests.procs:RealtimeProbe")]).run(duration=1.5)
    assert report.ok, report.failures
    _, _, policy, priority = report.stats["probe"].status.split("in force ")[-1].split()
    assert (policy, int(priority)) == ("FIFO", cfg.realtime.cpu_fifo_priority)
