"""A closing writer whose working threads run, or wait for a CPU, is getting on; one that is
stopped or blocked is not (runtime/thread_activity.py, recorder._watch_writers).

Found by `make test-loaded` (a CPU-bound process beside the suite): the state writer, closing
a successful episode with seconds of backlog, went 10.6 s without finishing a zarr write or
getting the CPU to report, and the recorder gave up on it: 'writer writer-state did not close
it; it stays uncommitted', exit 1, while the writer went on writing for minutes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from modpack.config import compose
from modpack.recording.messages import WriterStatus
from modpack.recording.recorder import Recorder
from modpack.runtime.thread_activity import ActivityWatch, thread_activity, work_threads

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


def test_a_thread_that_computes_is_active_and_one_that_sleeps_or_is_stopped_is_not():
    busy, busy_tid = _child()
    idle, idle_tid = _child("sleep")
    try:
        watch = ActivityWatch()
        watch.active("idle", idle.pid, [idle_tid])
        time.sleep(0.3)
        assert not watch.active("idle", idle.pid, [idle_tid])
        watch.active("busy", busy.pid, [busy_tid])
        assert _until(lambda: watch.active("busy", busy.pid, [busy_tid]))
        os.kill(busy.pid, signal.SIGSTOP)
        time.sleep(0.2)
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


def test_the_working_threads_are_the_loop_and_zarrs_not_the_others():
    started = threading.Event()
    other = threading.Thread(target=started.wait, name="writer-status", daemon=True)
    pool = threading.Thread(target=started.wait, name="zarr_pool_0", daemon=True)
    other.start()
    pool.start()
    try:
        ids = work_threads()
        assert threading.main_thread().native_id in ids and pool.native_id in ids and other.native_id not in ids
    finally:
        started.set()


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
        rec.episode, rec.state, rec._close_deadline = "episode_000001", "closing", 0.0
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
