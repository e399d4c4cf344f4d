"""Which processes stalled while the stack ran, and for how long.

A process that does not run sends nothing meanwhile, so two signs are watched: live, a
process whose report is overdue (it is stalled now); and, in each report, the longest pause
between two of its ticks and the part of it the loop did not spend waiting for a CPU (a
stall: stopped with SIGSTOP, blocked in a call, or a step that ran that long; the rest is the
host's load, runtime/pacing.RunQueueClock). A control loop (the bridge, the arms:
`LoopProcess.realtime`) that stalled longer than `bus.command_timeout` is a fault of the run:
the robot held meanwhile. Another process's budget is OTHER_BUDGET. A pause the host's load
explains is shown, never a fault: the robot's own hold covers it, and it is the machine's.
"""

from __future__ import annotations

OTHER_BUDGET = 1.0  # s a process other than a control loop may go without a tick
OVERDUE = 1.5  # s without a report (sent twice a second): stalled now


class StallWatch:
    def __init__(self, command_timeout: float):
        self.command_timeout = float(command_timeout)
        self.stalled: dict[str, float] = {}  # process -> longest stall past its budget (s)
        self.paused: dict[str, float] = {}  # process -> longest pause past its budget (s), any cause
        self._heard: dict[str, float] = {}
        self._control: dict[str, bool] = {}

    def budget(self, process: str) -> float:
        return self.command_timeout if self._control.get(process) else OTHER_BUDGET

    def on_report(self, process: str, gap_max_ms: float, stall_max_ms: float, control: bool, now: float,
                  counting: bool) -> None:
        """A process's report arrived; `counting`: the stack was running (not starting or stopping)."""
        self._heard[process] = now
        self._control[process] = bool(control)
        if not counting:
            return
        budget = self.budget(process)
        for seen, value in ((self.paused, gap_max_ms / 1e3), (self.stalled, stall_max_ms / 1e3)):
            if value > budget:
                seen[process] = max(seen.get(process, 0.0), value)

    def overdue(self, now: float) -> dict[str, float]:
        """Process -> s since its last report, for those whose report is overdue."""
        return {p: now - t for p, t in self._heard.items() if now - t > OVERDUE}

    def _budget_text(self, process: str) -> str:
        if self._control.get(process):
            return f"a control loop; budget bus.command_timeout = {self.command_timeout:g} s"
        return f"budget {OTHER_BUDGET:g} s"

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
