"""Bad input on every command is one line: `error: ...` on stderr, exit code 2, no traceback
(every `modpack bench` and every stage, each with one bad option); and a bench shows its
progress on stderr while it runs.

In-process (typer's CliRunner) where possible; two cases run the real command in a
subprocess, to see that no traceback reaches a terminal either."""

from __future__ import annotations

import subprocess
import sys

import re

import pytest
from typer.testing import CliRunner

from modpack.cli.main import app

runner = CliRunner()

BENCH = [
    # the two of issue 19: a traceback and exit 1 before
    (["bench", "head", "--video-robot", "arx6"], "bench head: --video-robot arx6: config: unknown robot option 'arx6'"),
    (["bench", "leader", "--leader-arm", "nope"], "bench leader: --leader-arm nope: no generated leader arm"),
    # Typer's own range and type checks (a usage box before): zero, negative, not a number
    (["bench", "bus", "--seconds", "0"], "bench bus: invalid value for '--seconds'"),
    (["bench", "bus", "--rounds", "-1"], "bench bus: invalid value for '--rounds'"),
    (["bench", "leader", "--arms", "3"], "bench leader: invalid value for '--arms'"),
    (["bench", "leader", "--seconds", "-5"], "bench leader: invalid value for '--seconds'"),
    (["bench", "leader", "--wake-latency-us", "-2"], "bench leader: invalid value for '--wake-latency-us'"),
    (["bench", "leader", "--sync-read", "quick"], "bench leader: --sync-read must be auto, fast or plain"),
    (["bench", "leader", "--slice-us", "50"], "bench leader: --slice-us must be at least 100"),
    (["bench", "base", "--seconds", "5"], "bench base: no such option: --seconds"),
    (["bench", "bus", "--case", "video"], "bench bus: no case matches --case video"),
    (["bench", "head", "--seconds", "abc"], "bench head: invalid value for '--seconds'"),
    (["bench", "sim", "--robot", "nope"], "bench sim: --robot must be one of arx5, rby1m"),
    (["bench", "sim", "--seconds", "0"], "bench sim: invalid value for '--seconds'"),
    (["bench", "record", "--seconds", "-1"], "bench record: invalid value for '--seconds'"),
    (["bench", "record", "--pipelines", "rust"], "bench record: --pipelines 'rust': give one or more of zarrs, zarr"),
    (["bench", "record", "--camera-writers", "0"], "bench record: invalid value for '--camera-writers'"),
    (["record", "record.write_pipeline=rust"], "record.write_pipeline"),
    (["bench", "data", "--batches", "0"], "bench data: invalid value for '--batches'"),
    (["bench", "data", "--episodes", "0"], "bench data: invalid value for '--episodes'"),
    (["bench", "data", "--dataset", "/nonexistent/dataset"], "/nonexistent/dataset"),  # one line before too (later)
    (["bench", "data", "robot=nope"], "bench data: config: unknown robot option 'nope'"),
    (["bench", "train", "--steps", "0"], "bench train: invalid value for '--steps'"),
    (["bench", "train", "policy.n_layer=0"], "bench train: config: policy.n_layer: 0 is outside"),
    (["bench", "deploy", "--seconds", "1"], "bench deploy: invalid value for '--seconds'"),
    (["bench", "deploy", "robot=nope"], "bench deploy: config: unknown robot option 'nope'"),
    (["bench", "deploy", "--checkpoint", "/nonexistent/latest.pt"], "bench deploy: no checkpoint at /nonexistent/latest.pt"),
    (["bench", "exit", "--trials", "0"], "bench exit: invalid value for '--trials'"),
    (["bench", "exit", "--load", "-1"], "bench exit: invalid value for '--load'"),
    (["bench", "bux"], "bench: no such command 'bux'"),
]

STAGES = [
    (["teleop", "robot=nope"], "config: unknown robot option 'nope'"),
    (["record", "task=nope"], "config: unknown task option 'nope'"),
    (["train", "task=nope"], "config: unknown task option 'nope'"),  # composed before torch loads
    (["train", "--multirun", "task=nope"], "config: unknown task option 'nope'"),
    (["deploy", "checkpoint=/nonexistent/latest.pt"], "no checkpoint at /nonexistent/latest.pt"),
    (["deploy", "--bogus"], "deploy: no such option: --bogus"),
    # a stage's own options: Typer's usage box before (the root app is OneLineUsage now)
    (["teleop", "--bogus"], "teleop: no such option: --bogus"),
    (["sim", "snapshot", "--seed", "-1"], "sim snapshot: invalid value for '--seed'"),
    (["data", "ls", "--root"], "option '--root' requires an argument"),
    (["nosuchstage"], "no such command 'nosuchstage'"),
    (["calibrate", "arms", "leader_arm=nope"], "config: unknown leader_arm option 'nope'"),
    (["calibrate", "webxr", "modules.base.device_model=pixel9"], "unknown phone model 'pixel9'"),
    (["data", "ls", "nope"], "nope"),
    (["data", "info", "nope"], "nope"),
    (["data", "check", "nope"], "nope"),
    (["data", "view", "nope", "1"], "nope"),
    (["data", "export", "nope", "--out", "x"], "nope"),
    (["leader", "generate", "robot=nope"], "config: unknown robot option 'nope'"),
    (["sim", "snapshot", "robot=nope"], "config: unknown robot option 'nope'"),
    (["config", "show", "robot=nope"], "config: unknown robot option 'nope'"),
]


def _assert_one_line(code: int, stderr: str, message: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, stderr
    assert "Traceback" not in stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert message in lines[0], lines[0]


@pytest.mark.parametrize("args,message", BENCH + STAGES, ids=[" ".join(args) for args, _ in BENCH + STAGES])
def test_bad_option_is_one_error_line_and_exit_2(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing a command might write lands in the tree
    result = runner.invoke(app, args)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    _assert_one_line(result.exit_code, result.stderr, message)


@pytest.mark.parametrize("args,message", BENCH[:2], ids=["head", "leader"])
def test_no_traceback_reaches_a_real_terminal(args, message):
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", *args], capture_output=True, text=True,
                          timeout=120)
    _assert_one_line(proc.returncode, proc.stderr, message)


def test_progress_counts_down_to_the_end(capsys):
    """The shared progress line: steps done of planned, time left from the planned seconds
    (scaled by what the finished steps really took), and how long it all took."""
    from modpack.cli.common import BenchProgress, duration

    assert [duration(s) for s in (0.4, 45, 80, 120, 3725)] == ["0 s", "45 s", "1 min 20 s", "2 min", "1 h 2 min"]
    now = [100.0]
    with BenchProgress("bench x", [10.0, 10.0, 20.0], "cases", clock=lambda: now[0]) as p:
        p("first")
        assert p.line() == "bench x: 0/3 cases, 40 s left: first"
        now[0] += 4.0
        assert p.left_s() == pytest.approx(36.0)  # counts down within a step
        now[0] += 16.0
        p("second")  # the first took twice what was planned: the rest will too
        assert p.line() == "bench x: 1/3 cases, 1 min left: second"
        now[0] += 10.0
        assert p.left_s() == pytest.approx(50.0)
        p("third")
        now[0] += 30.0
    assert capsys.readouterr().err.splitlines() == [
        "bench x: 0/3 cases, 40 s left: first", "bench x: 1/3 cases, 1 min left: second",
        "bench x: 2/3 cases, 30 s left: third", "bench x: 3/3 cases in 1 min"]  # 30 s for 20: x 1.5
    counted = BenchProgress("bench y", 2)  # equal steps: no time left until one is done
    counted("a")
    assert counted.line() == "bench y: 0/2 steps: a"


def test_a_bench_shows_its_progress_on_stderr_and_its_figures_on_stdout(monkeypatch):
    """`modpack bench base` (no options: the shortest bench), its two parts shortened here
    (2000 poses, 1 s of phone link instead of 20000 and 5 s) to keep the test short."""
    from modpack.modules.base import bench as base_bench

    mapping, link = base_bench.bench_mapping, base_bench.bench_link
    monkeypatch.setattr(base_bench, "bench_mapping", lambda: mapping(n=2000))
    monkeypatch.setattr(base_bench, "bench_link", lambda: link(seconds=1.0))
    result = runner.invoke(app, ["bench", "base"])
    assert result.exit_code == 0, result.output
    err = result.stderr.splitlines()
    assert len(err) == 3, result.stderr
    assert err[0].startswith("bench base: 0/2 steps, ") and err[0].endswith(" s left: pose mapping, 20000 phone poses")
    assert err[1].startswith("bench base: 1/2 steps, ") and "left: phone link" in err[1]
    assert err[2].startswith("bench base: 2/2 steps in ")
    assert "steps" not in result.stdout  # the figures alone on stdout
    assert "mapping us/pose" in result.stdout and "link rate Hz" in result.stdout


@pytest.mark.slow
def test_bench_bus_runs_end_to_end():
    """Issue 18: `modpack bench bus` had no test. One case (joint 200 B at 1 kHz), one short
    round, modpack and raw zenoh each in two real processes: the table comes out with both."""
    result = runner.invoke(app, ["bench", "bus", "--case", "1 kHz", "--rounds", "1", "--seconds", "1"])
    assert result.exit_code == 0, result.output
    rows = [line for line in result.stdout.splitlines() if "joint 200 B @ 1 kHz" in line]
    assert len(rows) == 2 and any("modpack" in r for r in rows) and any("raw zenoh" in r for r in rows), result.stdout
    for row in rows:  # sent and received: the subscriber got most of a second at 1 kHz
        sent, received = (int(x) for x in re.findall(r"│\s*(\d+)\s*│\s*(\d+)\s*│", row)[0])
        assert sent > 200 and received > 0.5 * sent, row
    assert "bench bus: 2/2 cases in" in result.stderr


@pytest.mark.slow
def test_bench_head_runs_end_to_end():
    """Issue 18: `modpack bench head` had no test: the neck IK figures and one second of the
    head camera streamed to a fake headset over WebRTC."""
    result = runner.invoke(app, ["bench", "head", "--seconds", "1"])
    assert result.exit_code == 0, result.output
    assert "tracking" in result.stdout and "unreachable" in result.stdout, result.stdout
    received = re.search(r"received_fps\s*│\s*([\d.]+)", result.stdout)
    assert received and float(received.group(1)) > 1.0, result.stdout  # frames reached the fake headset
