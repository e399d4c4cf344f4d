"""The supervisor with real processes: readiness, a killed process, a failing one, signals."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from modpack.bus.messages import JointCommand
from modpack.config import compose
from modpack.runtime.supervisor import ProcessSpec, Supervisor
from tests.conftest import wait_for_stream

pytestmark = pytest.mark.slow


def _cfg(port, *extra):
    # the default 60 s: on a loaded host (make test-loaded, 2026-12-24) a bridge and a worker
    # that imports torch were not ready after 20 s
    return compose([f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=60", *extra])


def _specs(*more):
    return [ProcessSpec("ticker", "tests.procs:Ticker"), ProcessSpec("listener", "tests.procs:Listener"), *more]


def _all_stopped(sup: Supervisor) -> bool:
    return all(p.exitcode is not None for p in sup.processes.values())


def test_runs_for_duration_and_collects_stats(port):
    sup = Supervisor(_cfg(port), _specs())
    report = sup.run(duration=2.0)
    assert report.ok, report.failures
    assert report.stopped_by == "duration reached"
    assert _all_stopped(sup)
    assert set(report.stats) == {"ticker", "listener"}
    # the ticker runs (200 Hz nominal): an order of magnitude, not its figure (`modpack bench`
    # has that), which a loaded machine misses
    assert 20 < report.stats["ticker"].rate_hz < 2000
    assert '"test/ticks"' in report.stats["listener"].streams


def test_processes_import_at_once_and_set_up_one_after_another(port, tmp_path):
    log = tmp_path / "setups.txt"
    specs = [ProcessSpec(name, "tests.procs:LogsItsSetup", {"log": str(log), "seconds": 1.5}) for name in ("a", "b", "c")]
    report = Supervisor(_cfg(port), specs).run(duration=0.5)
    assert report.ok, report.failures
    rows = [line.split() for line in log.read_text().splitlines()]
    assert [r[0] for r in rows] == ["a", "b", "c"]  # the specs' order
    start, end, spawned = ([float(r[i]) for r in rows] for i in (2, 3, 5))
    assert start[1] >= end[0] and start[2] >= end[1]  # one setup at a time: each waits for the last to be ready
    # but the last one was spawned and imported its code while the others set up (one after
    # another, it would have been spawned once the second was ready)
    assert spawned[2] < end[1]
    assert report.startup is not None and report.startup >= 4.5


def test_killed_process_stops_everything_and_is_named(port):
    killed = {}

    def kill_once(s: Supervisor) -> None:
        if s.phase == "running" and not killed and time.monotonic() - s.started_at > 0.5:
            os.kill(s.processes["listener"].pid, signal.SIGKILL)
            killed["at"] = time.monotonic()

    sup = Supervisor(_cfg(port), _specs(), on_tick=kill_once)
    report = sup.run(duration=20.0)
    assert killed
    assert not report.ok
    assert report.stopped_by == "listener failed"
    assert [f.process for f in report.failures] == ["listener"]
    assert "SIGKILL" in report.failures[0].reason
    assert _all_stopped(sup)
    assert report.elapsed < 10


def test_fatal_error_reason_is_reported(port):
    sup = Supervisor(_cfg(port), _specs(ProcessSpec("arms", "tests.procs:FailsAfter", {"after": 0.3})))
    report = sup.run(duration=20.0)
    assert [(f.process, f.reason) for f in report.failures] == [("arms", "servo 3 reports overload")]
    assert _all_stopped(sup)


def test_not_ready_times_out(port):
    cfg = compose([f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=2"])
    sup = Supervisor(cfg, [ProcessSpec("slow", "tests.procs:SlowStart")])
    report = sup.run(duration=5.0)
    assert report.failures[0].process == "slow"
    assert "not ready after 2 s" in report.failures[0].reason
    assert report.startup is None  # never all ready
    assert _all_stopped(sup)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_teleop_stops_cleanly_on_signal(port, sig):
    proc = subprocess.Popen(
        [sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "operator=scripted",
         f"bus.listen=[tcp/127.0.0.1:{port}]"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    # signalled once it runs: the scripted operator (started last) publishes its commands
    running = wait_for_stream("arx5", port, "cmd/left_arm", JointCommand)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert running, out + err
    assert proc.returncode == 0, err
    assert ("Ctrl-C" if sig == signal.SIGINT else "SIGTERM") in out
    assert "Traceback" not in err



def test_control_processes_never_import_torch(port):
    cfg = _cfg(port, "robot=rby1m", "operator=scripted")
    specs = [ProcessSpec("bridge", "modpack.bridge.bridge:Bridge"),
             ProcessSpec("operator", "modpack.operators.scripted:ScriptedOperator")]
    report = Supervisor(cfg, specs).run(duration=2.0)
    assert report.ok, report.failures  # the worker checks sys.modules after setup and twice a second


def test_torch_in_a_control_process_is_refused(port):
    report = Supervisor(_cfg(port), [ProcessSpec("bad", "tests.procs:ImportsTorch")]).run(duration=20.0)
    assert [(f.process, f.reason) for f in report.failures] == [
        ("bad", "torch was imported into the control process 'bad'")]


def test_malformed_reports_on_the_bus_are_counted_and_ignored(port):
    """Issue 16: one `BridgeStatus(report='{"left_arm": 5}')` aborted the run with a traceback,
    and a spoofed `@stats/bridge` with `streams='{"sent": 5}'` lost the summary. Now each is
    refused against its schema where it is decoded, counted, and the run goes on."""
    from rich.console import Console

    from modpack.bus.keys import BRIDGE_STATUS, STATS_PREFIX
    from modpack.bus.messages import BridgeStatus, ProcessStats
    from modpack.runtime.dashboard import live_view, summary

    sent = {}

    def spoof(sup: Supervisor) -> None:
        if sup.phase != "running":
            return
        if not sent:
            bridge = sup.bus.publisher(BRIDGE_STATUS, BridgeStatus)
            stats = sup.bus.publisher(f"{STATS_PREFIX}/bridge", ProcessStats)
            for _ in range(3):
                bridge.put(BridgeStatus(report='{"left_arm": 5}'))
                stats.put(ProcessStats(process="bridge", rate_hz=1.0, target_hz=1.0, period_err_p50_ms=0.0,
                                       period_err_p99_ms=0.0, gap_max_ms=0.0, stall_max_ms=0.0, stall_budget_s=1.0, control=False, overruns=0, ticks=1,
                                       streams='{"sent": 5}', status="spoofed"))
            sent["at"] = time.monotonic()
        elif sup.ignored_messages():
            sent["live"] = _render(live_view(sup))

    def _render(renderable) -> str:
        console = Console(record=True, width=200)
        console.print(renderable)
        return console.export_text()

    report = Supervisor(_cfg(port), _specs(), on_tick=spoof).run(duration=2.0)
    assert report.ok, report.failures
    assert {stream: n for stream, (n, _) in report.ignored.items()} == {BRIDGE_STATUS: 3, f"{STATS_PREFIX}/*": 3}
    assert "BridgeStatus.report: JSON" in report.ignored[BRIDGE_STATUS][1] and "got `int`" in report.ignored[BRIDGE_STATUS][1]
    assert "bridge" not in report.stats and report.bridge == {}  # neither reached a table
    text = _render(summary(report))
    assert "ignored malformed messages" in text and "bridge/status 3" in text and "ticker" in text
    assert "ignored malformed messages" in sent.get("live", "")


def test_a_stopped_process_is_shown_stalled_and_a_stalled_control_loop_is_a_fault(port):
    """Issue 16: a process stopped with SIGSTOP for 1 s went unflagged (exit 0). Now the live
    dashboard says it is stalled while it is, the summary says for how long, and a control loop
    that paused longer than bus.command_timeout fails the run."""
    from rich.console import Console

    from modpack.runtime.dashboard import live_view, summary

    specs = [ProcessSpec("control", "tests.procs:ControlTicker"), ProcessSpec("listener", "tests.procs:Listener")]
    seen: dict = {}

    def freeze(sup: Supervisor) -> None:
        if sup.phase != "running":
            return
        now = time.monotonic()
        if "stopped" not in seen and now - sup.started_at > 1.0:
            for name in ("control", "listener"):
                os.kill(sup.processes[name].pid, signal.SIGSTOP)
            seen["stopped"] = now
        elif "stopped" in seen and "resumed" not in seen:
            if "control" in sup.stalls.overdue(now) and "live" not in seen:
                console = Console(record=True, width=200)
                console.print(live_view(sup))
                seen["live"] = console.export_text()
            if now - seen["stopped"] > 2.5:
                for name in ("control", "listener"):
                    os.kill(sup.processes[name].pid, signal.SIGCONT)
                seen["resumed"] = now
        elif "resumed" in seen and now - seen["resumed"] > 1.5:
            sup.request_stop("scenario done")

    report = Supervisor(_cfg(port), specs, on_tick=freeze).run(duration=30)
    assert "stalled now: control (no report for" in seen.get("live", ""), seen.get("live")
    assert set(report.stalls) == {"control", "listener"}, report.stalls
    assert [f.process for f in report.failures] == ["control"]  # the listener is no control loop: shown, not a fault
    assert re.fullmatch(r"its control loop stalled [23]\.\d\d s \(a control loop; budget bus\.command_timeout = 0\.1 s\)",
                        report.failures[0].reason), report.failures[0].reason
    assert report.stalls["listener"].startswith("stalled 2.") or report.stalls["listener"].startswith("stalled 3.")
    console = Console(record=True, width=200)
    console.print(summary(report))
    assert "past the budget between two ticks: control stalled" in console.export_text()


def test_an_unstopped_run_has_no_stall(port):
    report = Supervisor(_cfg(port), [ProcessSpec("control", "tests.procs:ControlTicker")]).run(duration=2.0)
    assert report.ok and report.stalls == {}, (report.failures, report.stalls)


def test_background_work_at_idle_priority_stops_in_its_grace_on_a_busy_host(port):
    """SCHED_IDLE gets no CPU while anything else runs: a stop must leave it, or a renderer on a
    loaded machine misses its stop grace and is killed (found: `renderer: did not stop within 5 s`)."""
    import multiprocessing

    spinners = [multiprocessing.get_context("spawn").Process(target=_spin, args=(40.0,), daemon=True)
                for _ in range(2 * (os.cpu_count() or 1))]
    for p in spinners:
        p.start()
    try:
        report = Supervisor(_cfg(port), [ProcessSpec("idle", "tests.procs:IdleWork")]).run(duration=2.0)
    finally:
        for p in spinners:
            p.kill()
    assert not [f for f in report.failures if "did not stop" in f.reason], report.failures


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def _stop_slow(port, seconds: float, every: float, grace: float, limit: float | None):
    """Run a SlowTeardown briefly; (its report, how long the stop took, its exit code)."""
    spec = ProcessSpec("slow", "tests.procs:SlowTeardown", {"seconds": seconds, "every": every},
                       stop_grace=grace, stop_limit=limit)
    sup = Supervisor(_cfg(port), [spec])
    began = time.monotonic()
    report = sup.run(duration=1.0)
    return report, time.monotonic() - began - report.elapsed, sup.processes["slow"].exitcode


def test_a_stop_waits_for_a_teardown_that_still_makes_progress(port):
    """A writer on a loaded host may need minutes to write what it holds: killed at the end
    of its grace, that data was lost (`writer-state did not stop within 15 s and was killed`)."""
    report, _, code = _stop_slow(port, seconds=7.0, every=0.2, grace=3.0, limit=60.0)
    assert report.ok and code == 0, report.failures


def test_a_teardown_without_progress_is_killed_after_its_grace(port):
    report, stop_took, code = _stop_slow(port, seconds=60.0, every=0.0, grace=2.0, limit=60.0)
    assert [f.reason for f in report.failures] == ["did not stop within 2 s and was killed"]
    assert code == -signal.SIGKILL and stop_took < 30.0


def test_a_teardown_that_progresses_forever_is_killed_at_its_stop_limit(port):
    report, stop_took, code = _stop_slow(port, seconds=120.0, every=0.2, grace=2.0, limit=5.0)
    assert [f.reason for f in report.failures] == ["was still stopping after 5 s (its stop limit) and was killed"]
    assert code == -signal.SIGKILL and stop_took < 40.0


def test_a_second_ctrl_c_while_stopping_waits_no_longer_than_the_plain_grace(port):
    """The operator who asks again is not kept waiting on a writer's backlog (up to
    record.stop_limit): what still runs after its plain stop grace is killed."""
    spec = ProcessSpec("slow", "tests.procs:SlowTeardown", {"seconds": 120.0, "every": 0.2}, stop_grace=2.0, stop_limit=60.0)
    asked: dict = {}

    def ask_again(sup: Supervisor) -> None:
        if sup.phase == "stopping" and "at" not in asked:
            asked["at"] = time.monotonic()
            signal.raise_signal(signal.SIGINT)

    report = Supervisor(_cfg(port), [spec], on_tick=ask_again).run(duration=1.0)
    assert [f.process for f in report.failures] == ["slow"] and "was killed" in report.failures[0].reason
    assert time.monotonic() - asked["at"] < 15.0
    assert report.stopped_by == "duration reached"


def test_a_worker_exits_after_its_exit_handlers_and_threads(port, tmp_path):
    """Workers end with exit_now (no module teardown: 0.9 s of CPU with torch imported), which
    must keep what the interpreter's exit does that matters: exit handlers, non-daemon threads."""
    spec = ProcessSpec("late", "tests.procs:LeavesWorkForTheExit", {"folder": str(tmp_path)})
    report = Supervisor(_cfg(port), [spec]).run(duration=1.0)
    assert report.ok, report.failures
    assert (tmp_path / "atexit").read_text() == "ran"
    assert (tmp_path / "thread").read_text() == "finished"
