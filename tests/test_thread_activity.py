"""A closing writer whose working threads run, or wait for a CPU, is getting on; one that is
stopped or blocked is not (runtime/thread_activity.py, recorder._watch_writers).

Found by `make test-loaded` (a CPU-bound process beside the suite): the state writer, closing
a successful episode with seconds of backlog, went 10.6 s without finishing a zarr write or
getting the CPU to report, and the recorder gave up on it: 'writer writer-state did not close
it; it stays uncommitted', exit 1, while the writer went on writing for minutes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from modpack.config import compose
from modpack.recording.messages import WriterStatus
from modpack.recording.recorder import Recorder
from modpack.runtime.thread_activity import ActivityWatch, process_start, thread_activity, work_threads

# a child whose main thread computes (or, with an argument, sleeps), and says its thread id
CHILD = """
import sys, threading, time
print(threading.get_native_id(), flush=True)
if len(sys.argv) > 1:
    time.sleep(600)
while True:
    sum(range(1000))
"""


def _child(*args):
    proc = subprocess.Popen([sys.executable, "-c", CHILD, *args], stdout=subprocess.PIPE, text=True)
    tid = int(proc.stdout.readline())
    return proc, tid


def _stop(proc):
    proc.kill()
    proc.wait(timeout=60)


def _until(predicate, timeout=60.0):
    """Poll `predicate` until it holds (a loaded host may take its time to schedule the child)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _state(pid: int, tid: int) -> str:
    """A thread's scheduler state: R running or runnable, S asleep, T stopped."""
    with open(f"/proc/{pid}/task/{tid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def test_a_thread_that_computes_is_active_and_one_that_sleeps_or_is_stopped_is_not():
    busy, busy_tid = _child()
    idle, idle_tid = _child("sleep")
    try:
        watch = ActivityWatch()
        # asleep first: on a loaded host the child can wait for a CPU a good while between
        # saying its thread id and its sleep, and waiting for a CPU is activity (make test-loaded
        # failed here once with a 0.3 s look and no wait)
        assert _until(lambda: _state(idle.pid, idle_tid) == "S")
        watch.active("idle", idle.pid, [idle_tid])
        time.sleep(0.3)
        assert not watch.active("idle", idle.pid, [idle_tid])
        watch.active("busy", busy.pid, [busy_tid])
        assert _until(lambda: watch.active("busy", busy.pid, [busy_tid]))
        os.kill(busy.pid, signal.SIGSTOP)
        assert _until(lambda: _state(busy.pid, busy_tid) == "T")
        watch.active("busy", busy.pid, [busy_tid])  # whatever ran before the stop took hold
        time.sleep(0.3)
        assert not watch.active("busy", busy.pid, [busy_tid])
        os.kill(busy.pid, signal.SIGCONT)
        assert _until(lambda: watch.active("busy", busy.pid, [busy_tid]))
    finally:
        _stop(busy)
        _stop(idle)
    assert thread_activity(busy.pid, [busy_tid]) is None  # gone
    assert not ActivityWatch().active("none", None, None)


def test_the_working_threads_are_the_loop_and_zarrs_not_the_others(tmp_path):
    """The threads a real zarr write runs on (its codecs and file writes go to asyncio's default
    pool, "asyncio_N", unless zarr's threading.max_workers is set) are watched; a status thread
    is not."""
    import numpy as np
    import zarr
    from zarr.codecs import Crc32cCodec, ZstdCodec

    a = zarr.create_array(store=str(tmp_path / "a"), shape=(1000, 7), chunks=(100, 7), shards=(500, 7),
                          dtype="float64", compressors=[ZstdCodec(level=3), Crc32cCodec()])
    a[:300] = np.ones((300, 7))
    started = threading.Event()
    other = threading.Thread(target=started.wait, name="writer-status", daemon=True)
    other.start()
    try:
        ids = set(work_threads())
        zarrs = [t for t in threading.enumerate() if t.name.startswith(("asyncio_", "zarr"))]
        assert any(t.name.startswith("asyncio_") or t.name.startswith("zarr_pool") for t in zarrs), zarrs
        assert threading.main_thread().native_id in ids and {t.native_id for t in zarrs} <= ids
        assert other.native_id not in ids
    finally:
        started.set()


# a writer-like process: the bus up, then a zarrs write; which threads did the work?
ZARRS_CHILD = """
import json, os, sys, threading
from pathlib import Path
import numpy as np, zarr, zenoh
from zarr.codecs import Crc32cCodec, ZstdCodec
from modpack.recording import write_pipeline
from modpack.runtime.thread_activity import work_threads

def ran():
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            out[int(tid)] = int(open(f"/proc/self/task/{tid}/schedstat").read().split()[0])
        except OSError:
            pass
    return out

def comm(tid):
    return open(f"/proc/self/task/{tid}/comm").read().strip()

session = zenoh.open(zenoh.Config())
pub = session.declare_publisher("test/thread_activity")
root = Path(sys.argv[1])
group = zarr.open_group(str(root), mode="w", zarr_format=3)
group.create_array("x", shape=(400000, 7), chunks=(4096, 7), shards=(65536, 7), dtype="float64",
                   compressors=[ZstdCodec(level=3), Crc32cCodec()], fill_value=None)
array = write_pipeline.open_for_writing(root, {"x": "value"}, pipeline="zarrs")["x"]
data = np.random.default_rng(0).random((400000, 7))
before = ran()
array[:] = data
pub.put(b"x")
after = ran()
print(json.dumps({"work": work_threads(), "python": [t.native_id for t in threading.enumerate()],
                  "main_comm": open("/proc/self/comm").read().strip(),
                  "threads": {t: [comm(t), after[t] - before.get(t, 0)] for t in after}}), flush=True)
os._exit(0)
"""


def test_the_rust_threads_of_a_zarrs_write_are_watched_and_the_bus_threads_are_not(tmp_path):
    """zarrs encodes and stores on Rust threads Python never named: most of a write's CPU time
    is theirs. They are watched; zenoh's threads (which name themselves) are not."""
    out = subprocess.run([sys.executable, "-c", ZARRS_CHILD, str(tmp_path / "g")], capture_output=True,
                         text=True, timeout=300, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert out.returncode == 0, out.stderr[-2000:]
    found = json.loads(out.stdout.strip().splitlines()[-1])
    work, python = set(found["work"]), set(found["python"])
    threads = {int(t): (name, ns) for t, (name, ns) in found["threads"].items()}
    native = {t: v for t, v in threads.items() if t not in python}
    bus = {t for t, (name, _) in native.items() if re.match(r"^(app|acc|tx|rx|net)-\d+$", name)}
    rust = {t for t, (name, ns) in native.items() if t not in bus and ns > 0}
    assert bus, threads  # zenoh's own threads ("rx-0", "net-0", ...)
    assert rust and rust <= work, (rust, work)  # rayon's encoders and tokio's file writers
    assert not bus & work, (bus, work)
    total = sum(ns for t, (_, ns) in threads.items() if t not in bus)
    watched = sum(ns for t, (_, ns) in threads.items() if t in work)
    assert watched >= 0.9 * total, (watched, total, threads)


def test_activity_too_slow_for_one_look_adds_up_over_many(monkeypatch):
    """A writer mostly blocked on a slow disk runs a fraction of a millisecond between two
    looks at 20 Hz; over a second it has run many."""
    import modpack.runtime.thread_activity as activity

    total = [0.0]
    monkeypatch.setattr(activity, "thread_times", lambda pid, tids: {1: total[0]})
    watch = ActivityWatch()
    assert not watch.active("w", 1, [1])
    seen = []
    for _ in range(20):
        total[0] += 0.0003
        seen.append(watch.active("w", 1, [1]))
    assert sum(seen) >= 5 and not all(seen)


def test_a_pool_thread_that_ends_does_not_hide_the_others_work(monkeypatch):
    """zarrs' and object_store's blocking pools start and end threads as they go: an ended
    thread's time leaves the sum, which must not cancel what the others ran since."""
    import modpack.runtime.thread_activity as activity

    times = {1: 0.0, 2: 5.0}
    monkeypatch.setattr(activity, "thread_times", lambda pid, tids: dict(times))
    watch = ActivityWatch()
    assert not watch.active("w", 1, [1, 2])
    del times[2]  # a pool thread that had run 5 s ended
    times[1] = 0.01  # the loop ran 10 ms meanwhile
    assert watch.active("w", 1, [1, 2])
    times[3] = 0.002  # a new pool thread, 2 ms old: all of it is new
    assert watch.active("w", 1, [1, 3])
    assert not watch.active("w", 1, [1, 3])  # nothing since


def test_a_pid_the_kernel_gave_to_another_process_is_not_the_workers_activity(monkeypatch):
    """A writer that died leaves its pid free; the next process given it has a main thread of
    the same id, whose running must not read as the writer's work getting on."""
    import modpack.runtime.thread_activity as activity

    times, started = {7: 0.0}, [1000]
    monkeypatch.setattr(activity, "thread_times", lambda pid, tids: dict(times))
    monkeypatch.setattr(activity, "process_start", lambda pid: started[0])
    watch = ActivityWatch()
    assert not watch.active("w", 7, [7])
    times[7] = 1.0
    assert watch.active("w", 7, [7])
    started[0], times[7] = 2000, 3.0  # another process, started later, runs under pid 7
    assert not watch.active("w", 7, [7])


def test_a_processes_start_is_read_from_proc():
    mine = process_start(os.getpid())
    assert isinstance(mine, int) and process_start(os.getpid()) == mine
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.2)"])
    try:
        assert process_start(child.pid) >= mine  # started after this one
    finally:
        child.wait()
    assert process_start(child.pid) is None  # reaped: gone


def _report(pid, tids) -> WriterStatus:
    report = {"writer": "writer-state", "episode": "episode_000001", "state": "closing", "error": None,
              "closed": [], "writes": 7, "streams": {}, "pid": pid, "work_threads": tids}
    return WriterStatus(report=json.dumps(report))


@pytest.mark.parametrize("working", [True, False])
def test_the_recorder_waits_for_a_closing_writer_only_while_its_threads_work(tmp_path, working):
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}", "record.close_timeout=0.5"])
    rec = Recorder(cfg, bus=None, name="recorder", options={"writers": ["writer-state"], "streams": ["leader/left_arm"]})
    child, tid = _child() if working else _child("sleep")
    try:
        rec.episode, rec.state, rec._close_deadline, rec.until = "episode_000001", "closing", 0.0, time.monotonic()
        rec._on_writer(_report(child.pid, [tid]))  # one report, then nothing: the writer has no CPU to send more
        rec._watch_writers(time.monotonic())  # (the recorder looks from the episode's start)
        time.sleep(0.1)
        rec.writer_heard["writer-state"] = time.monotonic() - 10.0
        ends = time.monotonic() + 2.0
        silent = False
        while time.monotonic() < ends and not silent:
            now = time.monotonic()
            rec._watch_writers(now)
            silent = rec._writers_silent(now)
            time.sleep(0.05)
        assert silent is not working
    finally:
        _stop(child)


def test_a_writer_that_looks_busy_forever_is_given_up_on_at_the_stop_limit(tmp_path):
    """A writer spinning in a bug keeps its threads on a CPU: the close still ends, at
    record.stop_limit after the episode's end."""
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}", "record.close_timeout=0.3",
                   "record.stop_limit=1.0"])
    rec = Recorder(cfg, bus=None, name="recorder", options={"writers": ["writer-state"], "streams": ["leader/left_arm"]})
    child, tid = _child()
    try:
        rec.episode, rec.state, rec._close_deadline = "episode_000001", "closing", 0.0
        rec.until = time.monotonic()
        rec._on_writer(_report(child.pid, [tid]))
        rec._watch_writers(time.monotonic())
        ends, silent_at = time.monotonic() + 30.0, None
        while time.monotonic() < ends and silent_at is None:
            now = time.monotonic()
            rec._watch_writers(now)
            if rec._writers_silent(now):
                silent_at = now - rec.until
            time.sleep(0.05)
        assert silent_at is not None and silent_at >= 1.0, silent_at
    finally:
        _stop(child)


@pytest.mark.parametrize("working", [True, False])
def test_a_stop_with_an_episode_closing_waits_while_the_writer_works(tmp_path, working):
    """The stop path (Ctrl-C, the end of a run) waits as the episode's close does."""
    from modpack.recording import layout

    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}", "record.close_timeout=0.3",
                   "record.stop_limit=3.0"])
    rec = Recorder(cfg, bus=None, name="recorder", options={"writers": ["writer-state"], "streams": ["leader/left_arm"]})
    rec._send_event = lambda: None  # (no bus here)
    rec._publish_status = lambda now: None
    ds = layout.dataset_dir(tmp_path, "cloth")
    layout.open_dataset(ds, "cloth")
    rec.path = layout.create_episode(ds, "episode_000001", {})
    child, tid = _child() if working else _child("sleep")
    try:
        rec.episode, rec.state, rec.until = "episode_000001", "closing", time.monotonic()
        rec._close_deadline = rec.until + 0.3
        rec._on_writer(_report(child.pid, [tid]))
        started = time.monotonic()
        rec.teardown()
        took = time.monotonic() - started
    finally:
        _stop(child)
    assert rec.state == "idle" and rec.done[-1]["committed"] is False  # given up on, in the end
    assert (took >= 2.9) if working else (took < 2.5), took
