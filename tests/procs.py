"""Loop processes used by the supervisor and bus tests (spawned by import path)."""

from __future__ import annotations

import time

import numpy as np

from modpack.bus.messages import JointState
from modpack.recording.writer import Writer
from modpack.runtime.process import FatalError, LoopProcess


class Ticker(LoopProcess):
    """Publishes a counter at 200 Hz."""

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 200.0

    def setup(self) -> None:
        self.pub = self.bus.publisher("test/ticks", JointState)
        self.n = 0

    def step(self, now: float) -> None:
        self.n += 1
        z = np.zeros(1)
        self.pub.put(JointState(position=np.array([float(self.n)]), velocity=z, effort=z, gripper=z))


class Listener(LoopProcess):
    """Subscribes to the ticker."""

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 50.0

    def setup(self) -> None:
        self.sub = self.bus.subscribe("test/ticks", JointState)

    def step(self, now: float) -> None:
        pass


class FailsAfter(LoopProcess):
    """Raises a FatalError after `options["after"]` seconds."""

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 100.0
        self.t0 = time.monotonic()

    def step(self, now: float) -> None:
        if now - self.t0 > self.options.get("after", 0.5):
            raise FatalError("servo 3 reports overload")


class SlowStart(LoopProcess):
    """Never gets ready."""

    def setup(self) -> None:
        time.sleep(60)

    def step(self, now: float) -> None:
        pass


class LogsItsSetup(LoopProcess):
    """Appends "<name> setup <start> <end> spawned <t>" (monotonic s) to options["log"]; its
    setup takes options["seconds"]. `spawned` is when the process began importing this class."""

    def setup(self) -> None:
        start = time.monotonic()
        time.sleep(float(self.options.get("seconds", 0.0)))
        with open(self.options["log"], "a") as f:
            f.write(f"{self.name} setup {start} {time.monotonic()} spawned {IMPORTED_AT}\n")

    def step(self, now: float) -> None:
        pass


IMPORTED_AT = time.monotonic()  # when this worker imported its code


class ImportsTorch(LoopProcess):
    """A control process that (wrongly) imports torch."""

    def setup(self) -> None:
        import torch  # noqa: F401

    def step(self, now: float) -> None:
        pass


class RealtimeProbe(LoopProcess):
    """A realtime loop that reports, as its status, what the kernel says is in force while it
    runs: the CPU wake-up latency (us, PM QoS device), its own thread's slice (us), and its
    scheduling class and priority (FIFO or OTHER)."""

    realtime = True

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 50.0
        self.seen = "unread"

    def step(self, now: float) -> None:
        from modpack.runtime.realtime import thread_slice_us
        from tests.realtime_probe import effective_latency_us

        import os

        policy = "FIFO" if os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO else "OTHER"
        self.seen = f"{effective_latency_us()} {thread_slice_us()} {policy} {os.sched_getparam(0).sched_priority}"

    def status(self) -> str:
        return f"in force {self.seen}"


class SimulatedRealtimeProbe(RealtimeProbe):
    """The probe as a loop of a simulation or an emulator would be: its stall is no fault."""

    def stall_is_fault(self) -> bool:
        return False


class ControlTicker(Ticker):
    """A Ticker that is a control loop (its stalls past bus.command_timeout are faults)."""

    realtime = True


class IdleWork(Ticker):
    """Background work at SCHED_IDLE (as the camera renderer runs): only CPU time nothing else wants."""

    background = True
    background_policy = "idle"


class SlowTeardown(Ticker):
    """A teardown that takes `seconds`, telling the supervisor of its progress every `every`
    seconds (0: never), as a recorder's writer does while it writes its backlog."""

    def teardown(self) -> None:
        seconds, every = float(self.options.get("seconds", 5.0)), float(self.options.get("every", 0.2))
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(every or 0.1)
            if every:
                self.teardown_progress()


class SlowStoppingWriter(Writer):
    """The recorder's writer as a loaded host runs its stop: each zarr write of its teardown
    takes `write_s` seconds (the CPU it waits for), so what it holds takes longer to write than
    its stop grace, while it makes progress all along."""

    def teardown(self) -> None:
        self._stopping = True
        super().teardown()

    def _wrote(self) -> None:
        super()._wrote()
        if getattr(self, "_stopping", False):
            time.sleep(float(self.options.get("write_s", 1.0)))


class LeavesWorkForTheExit(LoopProcess):
    """Registers an exit handler and starts a non-daemon thread that finishes its file late:
    the worker's fast exit (runtime.process.exit_now) must still run the one and wait for the
    other, as the interpreter's own exit would."""

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 50.0

    def setup(self) -> None:
        import atexit
        import threading
        from pathlib import Path

        folder = Path(self.options["folder"])
        atexit.register(lambda: (folder / "atexit").write_text("ran"))

        def late() -> None:
            time.sleep(0.5)
            (folder / "thread").write_text("finished")

        self.late = threading.Thread(target=late, daemon=False)

    def step(self, now: float) -> None:
        pass

    def teardown(self) -> None:
        self.late.start()  # still running when the worker's run ends
