"""A loop that runs at a fixed rate in its own process, and the worker that hosts it.

The supervisor starts each process with `spawn` (never fork: zenoh runs threads), passes
the composed config as YAML, and waits for its ready message (a pipe). The worker opens the bus,
builds the loop object, paces `step()` with `RatePacer`, publishes `ProcessStats` twice a
second, and on SIGTERM/SIGINT (or an exception) tears down in a `finally:`.
"""

from __future__ import annotations

import atexit
import importlib
import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, ClassVar

from omegaconf import DictConfig, OmegaConf

from modpack.bus import Bus, BusSettings
from modpack.bus.keys import STATS_PREFIX
from modpack.bus.messages import ProcessStats
from modpack.runtime.idle_rescue import IdleRescue
from modpack.runtime.pacing import RatePacer
from modpack.runtime.realtime import Realtime
from modpack.bus.reports import to_json

STATS_PERIOD = 0.5  # s between ProcessStats messages
OTHER_STALL_BUDGET = 1.0  # s a process that is no control loop may go without a tick
BACKGROUND_STALL_BUDGET = 10.0  # s for bulk background work (a writer's flush or close blocks on the disk)
READY = b"ready"  # what a worker sends the supervisor when its setup is done
SETUP = b"setup"  # what the supervisor sends a worker when its turn to set up has come
STOPPING = b"stopping"  # what a worker sends while its teardown still makes progress: it extends its stop grace
STOPPING_PERIOD = 0.5  # s, the most often a teardown tells the supervisor it still makes progress
BACKGROUND_NICE = 0  # nice of background work (SCHED_BATCH alone: a fair share, but no preempting a loop on wake-up)
ORPHAN_GRACE = 20.0  # s an orphaned worker gets for its teardown (torque off, files closed) before it exits


class FatalError(RuntimeError):
    """A loop cannot go on (hardware alert, lost device): str() says why, for the operator."""


class LoopProcess:
    """Base of everything the supervisor runs: the bridge, modules, the scripted operator.

    Subclasses set `rate_hz` in `__init__` (from their config) and implement `step`.
    """

    kind: ClassVar[str] = "process"
    #: Control processes must stay free of torch (import time, memory, GIL-heavy threads);
    #: only a policy-inference process may set this.
    allows_torch: ClassVar[bool] = False
    #: A control loop that must wake on time makes the `realtime` config's requests (CPU wake-up
    #: latency, scheduler slice; runtime/realtime.py) while it runs; `realtime_requests` holds them.
    realtime: ClassVar[bool] = False
    #: Bulk work that must not delay a control loop (the recorder's writers): after setup its
    #: main thread, and the threads it starts, run at BACKGROUND_NICE under SCHED_BATCH, so a
    #: waking control loop preempts them; the bus's receiving threads keep their priority.
    background: ClassVar[bool] = False
    #: The scheduling class of background work: "batch" (a fair share of the CPU, never
    #: preempting on wake-up) or "idle" (only CPU time nothing else wants: for work that may
    #: fall behind, such as drawing simulated cameras, which would otherwise delay the bridge;
    #: a watcher moves a starved one to "batch", runtime/idle_rescue.py).
    background_policy: ClassVar[str] = "batch"

    def __init__(self, cfg: DictConfig, bus: Bus, name: str, options: dict | None = None):
        self.cfg = cfg
        self.bus = bus
        self.name = name
        self.options = dict(options or {})  # per-process settings chosen by the supervisor
        self.rate_hz: float = 100.0
        self.realtime_requests: Realtime | None = None  # set by the worker for realtime loops
        self._stopping_conn = None  # the supervisor's pipe, set by the worker for the teardown only
        self._stopping_sent = float("-inf")

    def stall_budget(self) -> float:
        """How long (s) this loop may stall between two ticks before the summary shows it
        (runtime/stalls.py): a control loop, bus.command_timeout (then it is a fault too);
        bulk background work, which blocks on the disk by design, BACKGROUND_STALL_BUDGET;
        any other, OTHER_STALL_BUDGET."""
        if self.realtime:
            return float(self.cfg.bus.command_timeout)
        return BACKGROUND_STALL_BUDGET if self.background else OTHER_STALL_BUDGET

    def stall_is_fault(self) -> bool:
        """Whether a stall past the budget fails the run: a control loop's does, unless what it
        drives is emulated or simulated on this machine (then a stall waits on that emulator,
        or the GIL of a thread the loaded host holds back: the host's load, shown, no fault)."""
        return bool(self.realtime)

    def setup(self) -> None:
        """Connect devices and declare streams; the process is 'ready' when this returns."""

    def step(self, now: float) -> None:
        raise NotImplementedError

    def teardown(self) -> None:
        """Always called, also after an exception: stop hardware, release devices."""

    def status(self) -> str:
        """A few words for the dashboard."""
        return "running"

    def teardown_progress(self) -> None:
        """Call while a long teardown still gets work done (a writer's block written): each call
        gives the process its stop grace (ProcessSpec.stop_grace) again from now, up to its
        stop_limit, so a loaded host's slow flush is waited for while a hung one is still
        killed. Outside the teardown, and at most every STOPPING_PERIOD, it does nothing."""
        conn, now = self._stopping_conn, time.monotonic()
        if conn is None or now - self._stopping_sent < STOPPING_PERIOD:
            return
        self._stopping_sent = now
        try:
            conn.send_bytes(STOPPING)
        except OSError:  # the supervisor is gone
            self._stopping_conn = None


def import_target(path: str) -> type[LoopProcess]:
    module_name, _, attr = path.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


class _NotStarted(Exception):
    """The run ended before this worker's turn to set up."""


_stopping = False  # this worker was told to stop: no more moves to a background class
_idle_rescue: IdleRescue | None = None  # the watcher of the loop's thread, once it entered SCHED_IDLE


class _StopFlag:
    def __init__(self) -> None:
        self.stop = False
        self.yielding = False  # the main thread runs as background work (SCHED_BATCH or SCHED_IDLE)

    def __call__(self, signum, frame) -> None:
        global _stopping
        self.stop = _stopping = True
        if self.yielding:
            _unyield_cpu()  # a stop is no background work: SCHED_IDLE would starve the teardown on a busy host


def _yield_cpu(policy: str = "batch") -> None:
    """BACKGROUND_NICE and SCHED_BATCH (or SCHED_IDLE) for this thread and every thread it
    starts from now on (Linux: per thread; no privilege needed). Once, after setup: os.nice
    adds to the niceness."""
    try:
        os.nice(BACKGROUND_NICE)
    except OSError:
        pass
    set_background_policy(policy)


def set_background_policy(policy: str) -> None:
    """Move the calling thread of a background process to SCHED_BATCH or ("idle") SCHED_IDLE,
    its niceness unchanged: e.g. a renderer that SCHED_IDLE starves on a host with no idle time
    (see renderer.py). The loop's thread enters SCHED_IDLE only with a watcher beside it that
    moves it to SCHED_BATCH when it stops beating (runtime/idle_rescue.py): starved, it could
    not notice it. Once the worker is stopping it stays in the normal class: a move back to
    SCHED_IDLE after the stop signal's handler ran would starve the teardown on a busy host."""
    global _idle_rescue
    if _stopping:
        return
    if policy == "idle" and _idle_rescue is None and threading.current_thread() is threading.main_thread():
        try:
            _idle_rescue = IdleRescue()
        except OSError:  # no watcher, no SCHED_IDLE
            policy = "batch"
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE if policy == "idle" else os.SCHED_BATCH, os.sched_param(0))
    except (OSError, AttributeError):
        return
    if _stopping:  # the signal landed between the check and the call
        _unyield_cpu()


def _unyield_cpu() -> None:
    """The normal scheduling class again for this thread (what it stops with gets a fair share)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


PR_SET_PDEATHSIG, PR_SET_NAME = 1, 15  # prctl(2) options


def _prctl(option: int, arg) -> None:
    """A Linux process setting; elsewhere (or where it fails) nothing happens."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(option, arg, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def name_process(name: str) -> None:
    """Show the process as `mp-<name>` in ps and top (Linux keeps 15 bytes of it)."""
    _prctl(PR_SET_NAME, f"mp-{name}".encode()[:15])


def die_with(parent: int) -> bool:
    """Ask the kernel for SIGTERM when this process's parent dies (PR_SET_PDEATHSIG); False
    when `parent` is already gone (it died before the request was made)."""
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    return os.getppid() == parent


def _watch_parent(parent: int, flag: "_StopFlag") -> None:
    """No worker outlives its supervisor: the kernel sends SIGTERM when the supervisor dies
    (PR_SET_PDEATHSIG), and a thread that sees the parent gone asks the loop to stop, then
    ends the process after ORPHAN_GRACE even if the main thread is stuck (a lock the dead
    supervisor held, a device that does not answer)."""
    if not die_with(parent):  # gone while this process was still starting: nothing is set up yet
        os._exit(3)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        flag.stop = True
        time.sleep(ORPHAN_GRACE)
        os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def run_worker(name: str, target: str, cfg_yaml: str, bus_settings: BusSettings, options: dict,
               ready_conn, error_queue, parent: int | None = None) -> None:
    """Entry point of a spawned process (see Supervisor). `parent` is the supervisor's pid, as
    it knew it: read here, it would already be init's if the supervisor died while this
    process was still starting."""
    name_process(name)
    flag = _StopFlag()
    parent = os.getppid() if parent is None else parent
    _watch_parent(parent, flag)
    signal.signal(signal.SIGTERM, flag)
    signal.signal(signal.SIGINT, flag)
    cfg = OmegaConf.create(cfg_yaml)
    bus = None
    loop: LoopProcess | None = None
    pacer: RatePacer | None = None
    stats_pub = None
    code = 0
    requests = None
    try:
        bus = Bus(bus_settings, name)
        stats_pub = bus.publisher(f"{STATS_PREFIX}/{name}", ProcessStats)
        loop_class = import_target(target)
        if not _wait_for_turn(ready_conn, flag):
            raise _NotStarted  # stopped (or the supervisor died) before its turn: nothing to tear down
        loop = loop_class(cfg, bus, name, options)
        if loop.realtime:
            requests = loop.realtime_requests = Realtime.from_config(cfg.get("realtime"))
            requests.open()
        loop.setup()
        if loop.background:
            # after setup: the bus's receiving threads exist and keep their priority (a starved
            # one drops messages); this thread and those it starts from now on (zarr's) yield
            _yield_cpu(loop.background_policy)
            flag.yielding = True
            if flag.stop:  # told to stop while it was changing class
                _unyield_cpu()
        _check_no_torch(loop)
        if requests is not None and loop.stall_is_fault():
            # after setup: the loop itself, not its set-up, runs ahead of everything. Only a loop
            # of real devices: one that drives a simulation or an emulator waits on processes of
            # this machine, and ahead of them it takes what they need (two MuJoCo stacks on two
            # cores held a recorder's writer 22 s and the episode stayed uncommitted)
            requests.enter_fifo()
        pacer = RatePacer(loop.rate_hz)
        try:
            ready_conn.send_bytes(READY)
        except OSError:  # the supervisor is gone
            flag.stop = True
        next_stats = time.monotonic()
        while not flag.stop:
            overruns = pacer.overruns
            now = pacer.wait()
            if _idle_rescue is not None:
                _idle_rescue.beat()
            if requests is not None:
                requests.tick(pacer.overruns > overruns)
            loop.step(now)
            if now >= next_stats:
                _publish_stats(stats_pub, loop, pacer, bus, now)
                next_stats = now + STATS_PERIOD
                _check_no_torch(loop)
    except _NotStarted:
        pass
    except FatalError as err:
        error_queue.put((name, str(err)))
        code = 1
    except Exception as err:  # report, then exit non-zero; the supervisor shows it
        detail = traceback.format_exc(limit=-3).strip().splitlines()
        where = next((line.strip() for line in reversed(detail) if line.strip().startswith("File ")), "")
        error_queue.put((name, f"{type(err).__name__}: {err}" + (f" ({where})" if where else "")))
        code = 1
    finally:
        if loop is not None:
            loop._stopping_conn = ready_conn
            try:
                loop.teardown()
            except Exception as err:
                error_queue.put((name, f"teardown failed: {type(err).__name__}: {err}"))
                code = 1
        if requests is not None:
            requests.close()  # the loop is over: withdraw its requests before anything else can fail
        if _idle_rescue is not None:
            _idle_rescue.close()
        if bus is not None:
            if loop is not None and pacer is not None and stats_pub is not None:
                _publish_stats(stats_pub, loop, pacer, bus, time.monotonic(), final=True)
                time.sleep(0.1)  # let the final stats leave before the session closes
            bus.close()
    exit_now(code)


def exit_now(code: int) -> None:
    """End the worker as the interpreter would, less its slowest part. Its threads are joined
    and its exit handlers run (multiprocessing's among them: its children, its queues' feeder
    threads), the standard streams flushed; then the process exits without tearing its modules
    down. That teardown took 0.9 s in a process that had imported torch, zenoh and MuJoCo, and
    1.6-2.2 s beside three CPU-bound processes (0.06 and 0.10 s this way: `modpack bench exit`):
    on a loaded 2-core host, after the worker's own teardown, it took a deploy's policy process
    past its 5 s stop grace, and it was killed."""
    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(code)


def _wait_for_turn(conn, flag: "_StopFlag") -> bool:
    """Every worker is spawned at once and imports its code in parallel with the others (most
    of a start-up), but the setups run one at a time, in the supervisor's order, as when the
    processes started one after another: a module sets up while the bridge already runs.
    False when the run stopped, or the supervisor died, before this worker's turn."""
    while not flag.stop:
        try:
            if conn.poll(0.1):
                return conn.recv_bytes() == SETUP
        except (EOFError, OSError):  # the supervisor is gone
            return False
    return False


def _check_no_torch(loop: LoopProcess) -> None:
    if not loop.allows_torch and "torch" in sys.modules:
        raise FatalError(f"torch was imported into the control process '{loop.name}'")


def _realtime_note(loop: LoopProcess) -> str:
    """The realtime requests, on the dashboard only when one was not granted."""
    requests = loop.realtime_requests
    return f"; {requests.describe()}" if requests is not None and requests.refused else ""


def _publish_stats(pub, loop: LoopProcess, pacer: RatePacer, bus: Bus, now: float, final: bool = False) -> None:
    streams = {
        "received": {sub.stream: sub.stats.summary(now) for sub in bus.subscriptions()},
        "sent": {pub.stream: pub.seq for pub in bus.publications()},
    }
    pauses = pacer.take_pauses()
    pub.put(ProcessStats(
        process=loop.name,
        rate_hz=pacer.measured_rate(),
        target_hz=pacer.rate_hz,
        period_err_p50_ms=pacer.period_error_ms(50),
        period_err_p99_ms=pacer.period_error_ms(99),
        gap_max_ms=pauses[0] * 1e3,
        stall_max_ms=pauses[1] * 1e3,
        stall_budget_s=loop.stall_budget(),
        control=loop.stall_is_fault(),
        overruns=pacer.overruns,
        ticks=pacer.ticks,
        streams=to_json(streams),
        status=("final: " if final else "") + loop.status() + _realtime_note(loop),
    ))
