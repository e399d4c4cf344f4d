"""Which processes stalled while the stack ran, and for how long.

A process that does not run sends nothing meanwhile, so two signs are watched: live, a
process whose report is overdue (it is stalled now); and, in each report, the longest pause
between two of its ticks and the part of it the loop did not spend waiting for a CPU (a
stall: stopped with SIGSTOP, blocked in a call, or a step that ran that long; the rest is the
host's load, runtime/pacing.RunQueueClock). A control loop of real devices (the bridge
of a robot, the arms on real servos: `LoopProcess.stall_is_fault`) that stalled longer than
its budget, `bus.command_timeout`, is a fault of the run: the robot held meanwhile. One that
drives an emulator or a simulation on this machine is shown, no fault: what it waited on
shares the loaded host's CPUs. Each process says its budget (`LoopProcess.stall_budget`).
A pause the host's load explains is shown, never a fault: the robot's own hold covers it, and
it is the machine's.
"""

from __future__ import annotations

OVERDUE = 1.5  # s without a report (sent twice a second): stalled now


class StallWatch:
    def __init__(self) -> None:
        self.stalled: dict[str, float] = {}  # process -> longest stall past its budget (s)
        self.paused: dict[str, float] = {}  # process -> longest pause past its budget (s), any cause
        self._heard: dict[str, float] = {}
        self._control: dict[str, bool] = {}
        self._budget: dict[str, float] = {}

    def on_report(self, process: str, gap_max_ms: float, stall_max_ms: float, budget: float, control: bool,
                  now: float, counting: bool) -> None:
        """A process's report arrived; `counting`: the stack was running (not starting or stopping)."""
        self._heard[process] = now
        self._control[process] = bool(control)
        self._budget[process] = budget
        if not counting:
            return
        for seen, value in ((self.paused, gap_max_ms / 1e3), (self.stalled, stall_max_ms / 1e3)):
            if value > budget:
                seen[process] = max(seen.get(process, 0.0), value)

    def overdue(self, now: float) -> dict[str, float]:
        """Process -> s since its last report, for those whose report is overdue."""
        return {p: now - t for p, t in self._heard.items() if now - t > OVERDUE}

    def _budget_text(self, process: str) -> str:
        if self._control.get(process):
            return f"a control loop; budget bus.command_timeout = {self._budget[process]:g} s"
        return f"budget {self._budget[process]:g} s"

    def report(self) -> dict[str, str]:
        """Process -> how it stalled or paused past its budget, for the summary."""
        out = {}
        for p in sorted(set(self.paused) | set(self.stalled)):
            if p in self.stalled:
                out[p] = f"stalled {self.stalled[p]:.2f} s ({self._budget_text(p)})"
            else:
                out[p] = (f"paused {self.paused[p]:.2f} s waiting for a CPU: the host was busy "
                          f"({self._budget_text(p)})")
        return out

    def faults(self) -> list[tuple[str, str]]:
        """(process, reason) for each control loop that stalled past bus.command_timeout."""
        return [(p, f"its control loop stalled {self.stalled[p]:.2f} s ({self._budget_text(p)})")
                for p in sorted(self.stalled) if self._control.get(p)]
