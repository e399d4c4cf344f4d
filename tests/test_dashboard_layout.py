"""Issue 19: the live dashboard and the summary in an 80-column terminal (`cmd…`, `trackin…`;
the summary needed about 160 columns). Rendered here from what the supervisor passes them,
for the stream sets of both robots and of the record stage, with long status, stall, fault
and rejection lines: at 80 columns and up every line fits, nothing is cut short with an
ellipsis and every name is whole; at 160 the one-row-per-stream tables are kept."""

from __future__ import annotations

import io
import json
import re
import time
from types import SimpleNamespace

import pytest
from rich.cells import cell_len
from rich.console import Console, Group

from modpack.bus import codec
from modpack.bus.messages import BridgeStatus, ProcessStats
from modpack.recording.console import episode_line, episodes_table, record_panel
from modpack.runtime.dashboard import live_view, stream_rows, summary
from modpack.runtime.stalls import StallWatch
from modpack.runtime.supervisor import Failure, RunReport

_ARMS = "tracking, bus 21.19 ms/tick, late 19, uncalibrated (emulated servos: offsets from motors.yaml)"
_BASE = "driving (phone 61 Hz; default p_u (not calibrated))"

#: robot -> process -> (status, streams it sends, streams it receives), as `modpack teleop
#: robot=... "modules=[arms,base,head]" operator=scripted` (and `modpack record`) run them
STACKS = {
    "arx5": {
        "bridge": ("tracking; 5 commands rejected",
                   ["camera/head", "camera/head/depth", "camera/left_wrist", "camera/right_wrist", "state/base",
                    "state/left_arm", "state/neck", "state/right_arm", "bridge/status"],
                   ["cmd/base", "cmd/left_arm", "cmd/neck", "cmd/right_arm"]),
        "arms": (_ARMS, ["cmd/left_arm", "cmd/right_arm", "leader/left_arm", "leader/right_arm"],
                 ["state/left_arm", "state/right_arm"]),
        "base": (_BASE, ["cmd/base", "base/teleop"], ["state/base"]),
        "head": ("tracking | 718 poses at 86 Hz, max gap 56 ms | xyz_rot6d 0.66 ms (p99 14.44) | video 87 frames "
                 "latency p50 65 p99 353 ms", ["cmd/neck", "head/status", "head/target"],
                 ["camera/head", "state/base", "state/neck"]),
        "operator": ("driving ", [], []),
    },
    "rby1m": {
        "bridge": ("tracking",
                   ["camera/head_left", "camera/head_right", "camera/left_wrist", "camera/right_wrist", "state/base",
                    "state/left_arm", "state/left_arm/wrench", "state/neck", "state/right_arm",
                    "state/right_arm/wrench", "state/torso", "bridge/status"],
                   ["cmd/base", "cmd/left_arm", "cmd/neck", "cmd/right_arm", "cmd/torso"]),
        "arms": (_ARMS, ["cmd/left_arm", "cmd/right_arm", "leader/left_arm", "leader/right_arm"],
                 ["state/left_arm", "state/right_arm"]),
        "base": (_BASE, ["cmd/base", "base/teleop"], ["state/base"]),
        "head": ("clamped: 245 mm / 5.9 deg out of reach | 645 poses at 78 Hz, max gap 203 ms | pitch_yaw 0.28 ms "
                 "(p99 16.49) | clamped 78 ticks | video 28 frames latency p50 167 p99 578 ms",
                 ["cmd/neck", "head/status", "head/target"],
                 ["camera/head_left", "camera/head_right", "state/base", "state/neck", "state/torso"]),
        "operator": ("driving torso", ["cmd/torso"], ["state/torso"]),
    },
    "record": {
        "bridge": ("tracking",
                   ["camera/head", "camera/head/depth", "camera/left_wrist", "camera/right_wrist", "state/base",
                    "state/left_arm", "state/neck", "state/right_arm", "bridge/status"],
                   ["cmd/base", "cmd/left_arm", "cmd/neck", "cmd/right_arm"]),
        "operator": ("driving left_arm, right_arm, neck, base", ["cmd/base", "cmd/left_arm", "cmd/neck", "cmd/right_arm"],
                     ["state/base", "state/left_arm", "state/neck", "state/right_arm"]),
        "recorder": ("recording episode_000012; 11 episodes", ["record/episode", "record/status"],
                     ["record/control", "record/writer/writer-cam0", "record/writer/writer-state"]),
        "writer-cam0": ("open; 4 streams", ["record/writer/writer-cam0"],
                        ["camera/head", "camera/head/depth", "camera/left_wrist", "camera/right_wrist", "record/episode"]),
        "writer-state": ("open; 8 streams", ["record/writer/writer-state"],
                         ["cmd/base", "cmd/left_arm", "cmd/neck", "cmd/right_arm", "state/base", "state/left_arm",
                          "state/neck", "state/right_arm", "record/episode"]),
    },
}
COMMAND_STREAMS = {"arx5": ["base", "left_arm", "neck", "right_arm"], "rby1m": ["base", "left_arm", "neck", "right_arm", "torso"],
                   "record": ["base", "left_arm", "neck", "right_arm"]}
ROBOT = {"arx5": "arx5", "rby1m": "rby1m", "record": "arx5"}
REJECTION = "a second sender (operator@5f1c0a9e2b7d4c3e81aa) while arms@0d9e8f7a6b5c4d3e92bb commands this stream"
IGNORED = {"@stats/*": (3, "ProcessStats.streams: JSON off its schema: Expected `object`, got `int` - at `$.sent`"),
           "bridge/status": (3, "BridgeStatus.report: JSON off its schema: Expected `object`, got `int` - at `$.left_arm`")}


def _received(i: int, final: bool) -> dict:
    """One subscription's summary, as modpack.bus.session.StreamStats sends it; large figures
    (an hour's run), one stream late (age > 200 ms), one dropping, one with bad messages."""
    return {"count": 1_799_000 + i, "rate_hz": None if final else 101.0 - i,
            "age_ms": None if final else 12.5 + 300 * (i % 5 == 3),
            "latency_p50_ms": 12.631 + i, "latency_p99_ms": 5407.619 - i, "mean_rate_hz": 499.7 - i if final else None,
            "dropped": 120 * (i % 4 == 1), "decode_errors": 3 * (i % 6 == 2), "out_of_order": 2 * (i % 6 == 2)}


def _through_the_bus(msg):
    """The message as the supervisor gets it: encoded, then decoded against its schema."""
    return codec.decode(type(msg), codec.encode(msg))


def _stats(stack: str, final: bool) -> dict[str, ProcessStats]:
    out = {}
    for n, (proc, (status, sent, received)) in enumerate(STACKS[stack].items()):
        streams = {"sent": {s: 1_800_000 + 7 * i for i, s in enumerate(sent)} | {f"@stats/{proc}": 7200},
                   "received": {s: _received(i + n, final) for i, s in enumerate(received)}}
        msg = ProcessStats(process=proc, rate_hz=499.9 - n, target_hz=500.0, period_err_p50_ms=18.959, period_err_p99_ms=5407.619,
                           gap_max_ms=12.0, stall_max_ms=1.0, stall_budget_s=0.1, control=proc == "bridge", overruns=1_234_567,
                           ticks=1_800_000, streams=json.dumps(streams), status=("final: " if final else "") + status)
        out[proc] = _through_the_bus(msg)
    return out


def _bridge(stack: str) -> dict:
    report = {name: {"state": "holding" if i == 1 else "tracking", "accepted": 1_800_000 + i, "clamped": 12 * i,
                     "rejected": 5 * (i == 0), "last_reject": REJECTION if i == 0 else None}
              for i, name in enumerate(COMMAND_STREAMS[stack])}
    return json.loads(_through_the_bus(BridgeStatus(report=json.dumps(report))).report)


def _stalls(stack: str, heard: float) -> StallWatch:
    """Two processes stalled past their budget (one a control loop: a fault), one paused by the
    host's load; the first two last heard at `heard`, the others now."""
    watch = StallWatch()
    procs = list(STACKS[stack])
    now = time.monotonic()
    for i, proc in enumerate(procs):
        stall = {0: 2400.0, 1: 3100.0}.get(i, 1.0)
        watch.on_report(proc, max(stall, 150.0 if i == 2 else 10.0), stall, 0.1, i == 0, heard if i < 2 else now, True)
    return watch


def live_sup(stack: str) -> SimpleNamespace:
    """What live_view reads of the Supervisor while it runs."""
    return SimpleNamespace(cfg=SimpleNamespace(robot=SimpleNamespace(name=ROBOT[stack])), phase="running",
                           started_at=time.monotonic() - 3600.0, stats=_stats(stack, final=False),
                           bridge_report=_bridge(stack), stalls=_stalls(stack, time.monotonic() - 5.0),
                           ignored_messages=lambda: dict(IGNORED))


def run_report(stack: str) -> RunReport:
    watch = _stalls(stack, time.monotonic())
    failures = [Failure(p, reason) for p, reason in watch.faults()]
    failures.append(Failure(list(STACKS[stack])[-1], "exited with code 1 (RuntimeError: the headset's video socket "
                                                     "closed while a frame was being sent; see the log above)"))
    return RunReport(_stats(stack, final=True), failures, _bridge(stack), "duration reached", 3600.0, 38.0,
                     watch.report(), dict(IGNORED))


RECORDER = {"state": "recording", "episode": "episode_000012", "dataset": "/data/modpack/cloth", "elapsed_s": 4.75,
            "done": [], "disk_free_gb": 77.2, "message": "writer-cam0 is 2.1 s behind: frames are queued in memory",
            "streams": {s: {"rows": 1_799_000 + i, "written": 1_799_000, "gaps": 3 * (i == 2), "stalled": i == 4,
                            "stalls": int(i == 4), "rate_hz": 101.3 - i} for i, s in enumerate(STACKS["record"]["writer-state"][2][:-1]
                                                                        + STACKS["record"]["writer-cam0"][2][:-1])},
            "unattended": 0}
EPISODES = [{"episode": "episode_000011", "outcome": "success", "committed": True, "duration_s": 10.0,
             "stopped_by": "duration reached", "errors": []},
            {"episode": "episode_000012", "outcome": None, "committed": False, "duration_s": 61.2,
             "stopped_by": "task.max_episode_s reached",
             "errors": ["writer-cam0: camera/left_wrist: no space left on device while writing chunk 41",
                        "episode metadata: [Errno 28] No space left on device"]}]


def test_an_episode_as_it_closes_is_one_line_with_its_count():
    """What `modpack record` prints per episode without the live view (a log, a recipe)."""
    ok, cut = EPISODES
    assert render(episode_line(ok, 11, 20), 200).strip() == "episode_000011: success, 10.0 s, committed (11 of 20)"
    text = render(episode_line(cut, 12), 400).strip()
    assert text.startswith("episode_000012: unlabelled, 61.2 s, NOT committed (12): writer-cam0: camera/left_wrist")


def render(renderable, width: int) -> str:
    console = Console(width=width, record=True, file=io.StringIO())  # no terminal: plain text, as in a CI log
    console.print(renderable)
    return console.export_text()


def _whole(word: str, text: str) -> bool:
    """`word` appears with nothing of a longer name either side (state/base is not state/base/x)."""
    return re.search(rf"(?<![\w/@-]){re.escape(word)}(?![\w/@-])", text) is not None


def check(text: str, width: int, stack: str, final: bool, lines: list[str]) -> None:
    too_long = [line for line in text.splitlines() if cell_len(line) > width]
    assert not too_long, "\n".join(too_long)
    assert "…" not in text, text
    streams = {name for row in stream_rows(_stats(stack, final)) for name in row[:3]} - {"-"}
    assert streams >= {"state/base", "cmd/left_arm"}
    missing = [name for name in sorted(streams | set(STACKS[stack]) | set(COMMAND_STREAMS[stack])) if not _whole(name, text)]
    assert not missing, (missing, text)
    # the states, statuses and rejections: every word of them whole (they wrap inside their cells)
    free = [status.removeprefix("final: ") for status, _, _ in STACKS[stack].values()] + [REJECTION, "holding", "tracking"]
    cut = [word for t in free for word in t.split() if not re.search(rf"(?<!\S){re.escape(word)}(?!\S)", text)]
    assert not cut, (cut, text)
    flat = " ".join(text.split())  # a line of text (a stall, a fault) wraps over the terminal's lines
    for line in lines:
        assert " ".join(line.split()) in flat, (line, text)


def _summary_lines(report: RunReport) -> list[str]:
    lines = ["past the budget between two ticks: " + "; ".join(f"{p} {what}" for p, what in sorted(report.stalls.items())),
             "ignored malformed messages (counted, not used): " + "; ".join(
                 f"{s} {n} (latest: {why})" for s, (n, why) in sorted(IGNORED.items()))]
    return lines + [f"FAILED {f.process}: {f.reason}" for f in report.failures]


@pytest.mark.parametrize("width", [80, 100, 130])  # each layout of each table (160: below)
@pytest.mark.parametrize("stack", ["arx5", "rby1m", "record"])
def test_the_summary_fits_the_terminal(stack, width):
    report = run_report(stack)
    assert len(report.failures) == 2 and len(report.stalls) == 3 and "a control loop" in report.failures[0].reason
    check(render(summary(report), width), width, stack, True, _summary_lines(report))


@pytest.mark.parametrize("width", [80, 100, 130])  # each layout of each table (160: below)
@pytest.mark.parametrize("stack", ["arx5", "rby1m", "record"])
def test_the_live_dashboard_fits_the_terminal(stack, width):
    sup = live_sup(stack)
    view = live_view(sup)
    if stack == "record":  # the record stage's live view: the recorder's panel over the dashboard
        view = Group(record_panel(RECORDER), view)
    text = render(view, width)
    procs = sorted(list(STACKS[stack])[:2])  # the two stalled now, by name
    check(text, width, stack, False, [f"modpack {ROBOT[stack]} | running |", "ignored malformed messages (counted, not used): "
                                      + "; ".join(f"{s} {n} (latest: {why})" for s, (n, why) in sorted(IGNORED.items()))])
    assert re.search(rf"stalled now: {procs[0]} \(no report for \d+\.\d s\), {procs[1]} \(no report for \d+\.\d s\)",
                     " ".join(text.split())), text
    if stack == "record":
        assert RECORDER["message"] in " ".join(text.split())
        assert all(_whole(s, text.split("modpack arx5 |")[0]) for s in RECORDER["streams"])  # the recorder's own table


@pytest.mark.parametrize("width", [80, 160])
def test_the_episodes_recorded_fit_the_terminal(width):
    text = render(episodes_table(EPISODES), width)
    assert max(cell_len(line) for line in text.splitlines()) <= width and "…" not in text, text
    flat = " ".join(text.split())
    for e in EPISODES:
        assert _whole(e["episode"], text)
        assert all(_whole(word, text) for word in e["stopped_by"].split())
        assert all(" ".join(err.split()) in flat or all(_whole(w, text) for w in err.split()) for err in e["errors"]), text
    assert "unlabelled" in text and "success" in text


def _one_line_rows(text: str, stack: str, final: bool) -> list[tuple]:
    """The streams that have a line of their own with their sender and receiver on it."""
    rows = stream_rows(_stats(stack, final))
    return [r for r in rows if not re.search(rf"│ {re.escape(r[0])} +│ {re.escape(r[1])} +│ {re.escape(r[2])} +│", text)]


@pytest.mark.parametrize("stack", ["arx5", "rby1m", "record"])
def test_a_wide_terminal_keeps_one_row_a_stream_and_a_process(stack):
    """No regression at 160 columns: every figure in a column of its own, one line a stream
    with its route, the status beside each process's figures, one-line headers; the same view
    at 80 columns (a terminal resized while it runs) takes the narrow layout."""
    sup = live_sup(stack)
    view = live_view(sup)
    wide, narrow = render(view, 160), render(view, 80)
    report = run_report(stack)
    for text, final in ((wide, False), (render(summary(report), 160), True)):
        check(text, 160, stack, final, _summary_lines(report) if final else [])
        assert _one_line_rows(text, stack, final) == []
        header = next(line for line in text.splitlines() if "period err p50 ms" in line)
        assert "period err p99 ms" in header and "status" in header
        assert any("latency p50 ms" in line and "latency p99 ms" in line and "received" in line for line in text.splitlines())
        assert re.search(r"│ bridge +│ +\d+\.\d +│ +500 │ +18\.959 │ +5407\.619 │ +1234567 │ tracking", text), text
    assert "age ms" in wide
    assert _one_line_rows(narrow, stack, False) == stream_rows(sup.stats)  # the narrow view: route under the name
    assert max(cell_len(line) for line in narrow.splitlines()) <= 80
