"""The live dashboard and the end-of-run summary, rendered with rich from what the
supervisor has heard on the bus (ProcessStats and the bridge's status)."""

from __future__ import annotations

import json
import time

from rich.console import Group
from rich.table import Table
from rich.text import Text

from modpack.runtime.supervisor import RunReport, Supervisor


def fmt(value, spec: str = ".1f", none: str = "-") -> str:
    """A figure for a table cell; `none` where there is none yet."""
    return none if value is None else format(value, spec)


def process_table(stats: dict, title: str = "processes") -> Table:
    table = Table(title=title, title_justify="left", expand=False)
    for col in ("process", "rate Hz", "target Hz", "period err p50 ms", "period err p99 ms", "overruns", "status"):
        table.add_column(col, justify="left" if col in ("process", "status") else "right")
    for name, s in sorted(stats.items()):
        table.add_row(name, fmt(s.rate_hz), fmt(s.target_hz, ".0f"), fmt(s.period_err_p50_ms, ".3f"),
                      fmt(s.period_err_p99_ms, ".3f"), str(s.overruns), s.status.removeprefix("final: "))
    return table


def _streams(stats: dict) -> dict[str, dict]:
    out = {}
    for proc, s in stats.items():
        try:
            out[proc] = json.loads(s.streams)
        except ValueError:
            continue
    return out


def stream_rows(stats: dict) -> list[tuple[str, str, str, int | None, dict | None]]:
    """(stream, sender, receiver, sent count, receive stats) for every stream seen."""
    streams = _streams(stats)
    senders: dict[str, tuple[str, int]] = {}
    for proc, st in streams.items():
        for stream, count in st.get("sent", {}).items():
            if not stream.startswith("@"):
                senders[stream] = (proc, count)
    rows = []
    received = set()
    for proc, st in streams.items():
        for stream, summary in st.get("received", {}).items():
            if stream.startswith("@"):
                continue
            sender, count = senders.get(stream, ("-", None))
            rows.append((stream, sender, proc, count, summary))
            received.add(stream)
    for stream, (sender, count) in senders.items():
        if stream not in received and not stream.startswith("bridge/"):
            rows.append((stream, sender, "-", count, None))
    return sorted(rows)


def stream_table(stats: dict, final: bool, title: str = "streams") -> Table:
    table = Table(title=title, title_justify="left", expand=False)
    cols = ["stream", "from", "to", "sent", "received", "rate Hz", "latency p50 ms", "latency p99 ms", "dropped", "bad"]
    if not final:
        cols.insert(6, "age ms")
    for col in cols:
        table.add_column(col, justify="left" if col in ("stream", "from", "to") else "right")
    for stream, sender, receiver, sent, st in stream_rows(stats):
        row = [stream, sender, receiver, fmt(sent, "d")]
        if st is None:
            row += ["-"] * (len(cols) - len(row))
            table.add_row(*row)
            continue
        rate = st.get("mean_rate_hz") if final else st.get("rate_hz")
        row += [str(st["count"]), fmt(rate)]
        if not final:
            age = st.get("age_ms")
            row.append(Text(fmt(age), style="red" if age is not None and age > 200 else ""))
        row += [fmt(st["latency_p50_ms"], ".3f"), fmt(st["latency_p99_ms"], ".3f"), str(st["dropped"]),
                str(st["decode_errors"] + st.get("out_of_order", 0))]  # bad: malformed, or out of order
        table.add_row(*row)
    return table


def bridge_table(report: dict) -> Table:
    table = Table(title="bridge safety", title_justify="left", expand=False)
    for col in ("command stream", "state", "accepted", "clamped", "rejected", "last rejection"):
        table.add_column(col, justify="right" if col in ("accepted", "clamped", "rejected") else "left")
    for name, s in sorted(report.items()):
        style = "yellow" if s["state"] == "holding" else ""
        table.add_row(name, Text(s["state"], style=style), str(s["accepted"]), str(s["clamped"]),
                      str(s["rejected"]), s["last_reject"] or "-")
    return table


def live_view(sup: Supervisor) -> Group:
    elapsed = time.monotonic() - sup.started_at
    header = Text(f"modpack {sup.cfg.robot.name} | {sup.phase} | {elapsed:6.1f} s | Ctrl-C stops", style="bold")
    parts = [header, process_table(sup.stats), stream_table(sup.stats, final=False)]
    if sup.bridge_report:
        parts.append(bridge_table(sup.bridge_report))
    overdue = sup.stalls.overdue(time.monotonic())
    if overdue:
        parts.append(Text("stalled now: " + ", ".join(f"{p} (no report for {s:.1f} s)" for p, s in sorted(overdue.items())),
                          style="bold red"))
    ignored = sup.ignored_messages()
    if ignored:
        parts.append(ignored_line(ignored))
    return Group(*parts)


def ignored_line(ignored: dict[str, tuple[int, str]]) -> Text:
    """The malformed messages the supervisor refused, by stream, with the latest reason (they
    never reach a table)."""
    counts = "; ".join(f"{stream} {n} (latest: {why})" for stream, (n, why) in sorted(ignored.items()))
    return Text(f"ignored malformed messages (counted, not used): {counts}", style="yellow")


def summary(report: RunReport) -> Group:
    parts = [
        Text(f"stopped: {report.stopped_by} after {report.elapsed:.1f} s"
             + (f" (start-up: every process ready in {report.startup:.1f} s)" if report.startup is not None else ""),
             style="bold"),
        process_table(report.stats, "processes (whole run)"),
        stream_table(report.stats, final=True, title="streams (whole run)"),
    ]
    if report.bridge:
        parts.append(bridge_table(report.bridge))
    if report.stalls:
        parts.append(Text("past the budget between two ticks: "
                          + "; ".join(f"{p} {what}" for p, what in sorted(report.stalls.items())), style="yellow"))
    if report.ignored:
        parts.append(ignored_line(report.ignored))
    for f in report.failures:
        parts.append(Text(f"FAILED {f.process}: {f.reason}", style="bold red"))
    return Group(*parts)
