"""The supervisor: starts the bridge and the modules, each in its own process, waits until
each is ready, watches them (exit codes and bus liveliness) and the dashboard, and stops
everything cleanly on Ctrl-C, SIGTERM, the end of `duration`, or the death of any process,
saying which process failed and why."""

from __future__ import annotations

import json
import multiprocessing as mp
from multiprocessing.connection import wait as wait_for_any
import os
import queue
import re
import signal
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

from omegaconf import OmegaConf

from modpack.bus import Bus, BusSettings
from modpack.bus.keys import BRIDGE_STATUS, STATS_PREFIX
from modpack.runtime.stalls import StallWatch
from modpack.bus.messages import BridgeStatus, ProcessStats
from modpack.runtime.ports import free_tcp_port
from modpack.runtime.process import READY, SETUP, STOPPING, run_worker

POLL = 0.1  # s between health checks
STOP_GRACE = 5.0  # s a process gets to stop after SIGTERM before it is killed


@dataclass
class ProcessSpec:
    name: str  # process name, unique; shown on the dashboard
    target: str  # "package.module:Class" of a LoopProcess subclass
    options: dict = field(default_factory=dict)  # extra settings for that class
    stop_grace: float = STOP_GRACE  # s it gets to stop after SIGTERM, given again each time its teardown reports progress (LoopProcess.teardown_progress), before it is killed
    stop_limit: Optional[float] = None  # s the longest its stop may take however it progresses; None: stop_grace
    stop_wave: int = 0  # processes stop in waves, lowest first, each wave gone before the next is told: the bridge 1 (last)


@dataclass
class Failure:
    process: str
    reason: str


@dataclass
class RunReport:
    stats: dict[str, ProcessStats]
    failures: list[Failure]
    bridge: dict
    stopped_by: str
    elapsed: float  # s from the moment every process was ready (or start-up ended) to the stop
    startup: Optional[float] = None  # s from the first spawn until every process was ready; None: never
    stalls: dict = field(default_factory=dict)  # process -> how it stalled or paused past its budget (text)
    ignored: dict = field(default_factory=dict)  # stream -> (count, latest reason) of malformed messages the supervisor refused

    @property
    def ok(self) -> bool:
        return not self.failures


def resolve_listen(endpoints: list[str]) -> list[str]:
    """Replace a port of 0 by a free port, so children know where to connect."""
    return [re.sub(r":0$", f":{free_tcp_port()}", e) if e.startswith(("tcp/", "tls/")) else e for e in endpoints]


def child_connect(listen: list[str], extra: list[str]) -> list[str]:
    """Endpoints a child connects to: the supervisor's (wildcards made loopback) and any extra."""
    local = [e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]") for e in listen]
    return local + [e for e in extra if e not in local]


class Supervisor:
    def __init__(self, cfg, specs: list[ProcessSpec], on_tick: Optional[Callable[["Supervisor"], None]] = None):
        self.cfg = cfg
        self.specs = specs
        self.on_tick = on_tick
        self.ctx = mp.get_context("spawn")
        self.processes: dict[str, mp.Process] = {}
        self.ready: dict[str, object] = {}
        self.errors = self.ctx.Queue()
        self.stats: dict[str, ProcessStats] = {}
        self.bridge_report: dict = {}
        self.alive_on_bus: dict[str, bool] = {}
        self.failures: list[Failure] = []
        self.started_at = time.monotonic()
        self.phase = "starting"
        self.startup: Optional[float] = None  # s until every process was ready (set when they are)
        self._stop_reason: Optional[str] = None
        self._hurry = False  # a second Ctrl-C while stopping: progress no longer extends a grace
        self.bus: Optional[Bus] = None  # the supervisor's own bus connection, while it runs (for on_tick)
        self.stalls = StallWatch()

    # -- signals
    def _on_signal(self, signum, frame) -> None:
        if self.phase == "stopping":  # asked again: no more waiting on progress, the plain grace
            self._hurry = True
        self._stop_reason = self._stop_reason or ("Ctrl-C" if signum == signal.SIGINT else "SIGTERM")

    def request_stop(self, reason: str) -> None:
        self._stop_reason = reason

    # -- bus callbacks
    def _on_stats(self, msg: ProcessStats) -> None:
        self.stats[msg.process] = msg
        self.stalls.on_report(msg.process, msg.gap_max_ms, msg.stall_max_ms, msg.stall_budget_s, msg.control,
                              time.monotonic(), self.phase == "running")

    def _on_bridge_status(self, msg: BridgeStatus) -> None:
        try:
            self.bridge_report = json.loads(msg.report)
        except ValueError:
            pass

    def _on_liveliness(self, name: str, alive: bool) -> None:
        self.alive_on_bus[name] = alive

    # -- life cycle
    def run(self, duration: Optional[float]) -> RunReport:
        bus_cfg = self.cfg.bus
        listen = resolve_listen(list(bus_cfg.listen))
        settings = BusSettings.from_config(bus_cfg, self.cfg.robot.name, listen=listen)
        child_settings = BusSettings.from_config(
            bus_cfg, self.cfg.robot.name, listen=[settings.local_endpoint], connect=child_connect(listen, list(bus_cfg.connect))
        )
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        bus = self.bus = Bus(settings, "supervisor")
        try:
            bus.subscribe(f"{STATS_PREFIX}/*", ProcessStats, self._on_stats)
            bus.subscribe(BRIDGE_STATUS, BridgeStatus, self._on_bridge_status)
            bus.watch_processes(self._on_liveliness)
            cfg_yaml = OmegaConf.to_yaml(self.cfg, resolve=True)
            spawned = time.monotonic()
            if self._start_all(cfg_yaml, child_settings, float(bus_cfg.ready_timeout)):
                self.phase = "running"
                self.started_at = time.monotonic()
                self.startup = self.started_at - spawned
                self._monitor(duration)
                self.failures += [Failure(p, reason) for p, reason in self.stalls.faults()]
        finally:
            self.phase = "stopping"
            self._stop_all()
            self._drain_errors()
            time.sleep(0.2)  # final stats in flight
            ignored = self.ignored_messages()
            self.bus = None
            bus.close()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
        return RunReport(dict(self.stats), list(self.failures), dict(self.bridge_report),
                         self._stop_reason or "finished", time.monotonic() - self.started_at, self.startup,
                         self.stalls.report(), ignored)

    def ignored_messages(self) -> dict[str, tuple[int, str]]:
        """Stream -> (count, the latest reason) of the messages the supervisor's own subscriptions
        refused as malformed (a JSON report off its schema, bytes that are no message): counted
        here, never used."""
        bus = self.bus
        if bus is None:
            return {}
        return {sub.stream: (sub.stats.decode_errors, sub.stats.last_decode_error)
                for sub in bus.subscriptions() if sub.stats.decode_errors}

    def _start_all(self, cfg_yaml: str, settings: BusSettings, ready_timeout: float) -> bool:
        """Spawn every process at once (their imports overlap), then let each set up in turn and
        wait until it is ready before the next one's turn: the order is the specs' order, the
        bridge first. A process's ready_timeout counts from its turn."""
        for spec in self.specs:
            # Readiness comes through a pipe, not an Event: an Event's lock held by a supervisor
            # that dies (SIGKILL) would block the child's set() forever.
            ready, ready_child = self.ctx.Pipe(duplex=True)
            proc = self.ctx.Process(
                target=run_worker, name=f"modpack-{spec.name}",
                args=(spec.name, spec.target, cfg_yaml, settings, spec.options, ready_child, self.errors, os.getpid()),
            )
            proc.start()
            ready_child.close()
            self.processes[spec.name] = proc
            self.ready[spec.name] = ready
        for spec in self.specs:
            try:
                self.ready[spec.name].send_bytes(SETUP)
            except OSError:  # it already exited: _wait_ready says how
                pass
            if not self._wait_ready(spec.name, ready_timeout):
                return False
        return True

    def _wait_ready(self, name: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        proc, ready = self.processes[name], self.ready[name]
        while time.monotonic() < deadline:
            try:
                if ready.poll(POLL) and ready.recv_bytes() == READY:
                    return True
            except (EOFError, OSError):  # the child closed its end: it exited before it was ready
                time.sleep(POLL)
            if self._stop_reason:
                return False
            if proc.exitcode is not None:
                self._drain_errors()
                if not any(f.process == name for f in self.failures):
                    self.failures.append(Failure(name, f"exited during start-up (exit code {proc.exitcode})"))
                return False
            if self.on_tick:
                self.on_tick(self)
        self.failures.append(Failure(name, f"not ready after {timeout:.0f} s (bus.ready_timeout)"))
        return False

    def _monitor(self, duration: Optional[float]) -> None:
        end = None if duration is None else self.started_at + duration
        lost_since: dict[str, float] = {}
        while self._stop_reason is None:
            time.sleep(POLL)
            now = time.monotonic()
            if end is not None and now >= end:
                self._stop_reason = "duration reached"
                break
            self._drain_errors()
            for name, proc in self.processes.items():
                if proc.exitcode is not None:
                    if not any(f.process == name for f in self.failures):
                        self.failures.append(Failure(name, _describe_exit(proc.exitcode)))
                    self._stop_reason = f"{name} failed"
                elif self.alive_on_bus.get(name) is False:
                    # Token gone but the process still runs: it lost the bus. Give it a second.
                    since = lost_since.setdefault(name, now)
                    if now - since > 1.0:
                        self.failures.append(Failure(name, "lost its bus connection (liveliness token vanished)"))
                        self._stop_reason = f"{name} failed"
                else:
                    lost_since.pop(name, None)
            if self.on_tick:
                self.on_tick(self)

    def _stop_all(self) -> None:
        # Modules first, the bridge last (stop_wave), so the robot holds while its command
        # sources stop: a wave is told to stop only once the one before it is gone.
        spec_of = {spec.name: spec for spec in self.specs}
        for wave in sorted({spec_of[name].stop_wave for name in self.processes}):
            names = [name for name in reversed(list(self.processes)) if spec_of[name].stop_wave == wave]
            self._stop([spec_of[name] for name in names])

    def _stop(self, specs: list[ProcessSpec]) -> None:
        """SIGTERM to each at once; each then has its stop_grace to exit, renewed whenever its
        teardown reports progress, up to its stop_limit; else SIGKILL."""
        for spec in specs:
            if self.processes[spec.name].exitcode is None:
                self.processes[spec.name].terminate()
        started = time.monotonic()
        deadline = {spec.name: started + spec.stop_grace for spec in specs}
        limit = {spec.name: started + max(spec.stop_grace, spec.stop_limit or 0.0) for spec in specs}
        pending = list(specs)
        while pending:
            now = time.monotonic()
            for spec in list(pending):
                proc = self.processes[spec.name]
                if self._reported_progress(spec.name) and not self._hurry:
                    deadline[spec.name] = min(limit[spec.name], max(deadline[spec.name], now + spec.stop_grace))
                if self._hurry:
                    deadline[spec.name] = min(deadline[spec.name], max(started + spec.stop_grace, now))
                if proc.exitcode is not None:
                    pending.remove(spec)
                elif now >= deadline[spec.name]:
                    proc.kill()
                    proc.join(1.0)
                    pending.remove(spec)
                    self.failures.append(Failure(spec.name, _kill_reason(spec, now - started, deadline[spec.name] >= limit[spec.name])))
            if pending and self.on_tick:
                try:  # the live view goes on: it shows who the stop waits for
                    self.on_tick(self)
                except Exception:
                    pass
            if pending:
                wait_for_any([self.processes[s.name].sentinel for s in pending]
                             + [self.ready[s.name] for s in pending if s.name in self.ready], timeout=POLL)

    def _reported_progress(self, name: str) -> bool:
        """Whether the process said its teardown still makes progress since the last look."""
        conn, seen = self.ready.get(name), False
        try:
            while conn is not None and conn.poll(0):
                seen = conn.recv_bytes() == STOPPING or seen
        except (EOFError, OSError):  # it closed its end: it exits (and nothing is left to wait on)
            self.ready.pop(name, None)
        return seen

    def _drain_errors(self) -> None:
        while True:
            try:
                name, reason = self.errors.get_nowait()
            except (queue.Empty, OSError, ValueError):
                return
            if not any(f.process == name and f.reason == reason for f in self.failures):
                self.failures.append(Failure(name, reason))


def _kill_reason(spec: ProcessSpec, waited: float, at_limit: bool) -> str:
    if waited <= spec.stop_grace + 2 * POLL:
        return f"did not stop within {spec.stop_grace:.0f} s and was killed"
    if at_limit:
        return f"was still stopping after {waited:.0f} s (its stop limit) and was killed"
    return f"made no progress for {spec.stop_grace:.0f} s while stopping ({waited:.0f} s in) and was killed"


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    if code == 0:
        return "exited unexpectedly (exit code 0)"
    return f"exited with code {code}"
