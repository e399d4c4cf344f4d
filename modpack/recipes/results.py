"""The recipe's results: each variant's evaluation.json (written by `modpack deploy`) read and
checked, and summed up as a table by variant x scenario (results.md) and a bar plot of the
success rate (success.png, matplotlib's Agg backend: no display needed).

evaluation.json, as deploy writes it:

    {"checkpoint": str, "task": str,
     "episodes": [{"episode": str, "seed": int, "scenario": {...}, "success": bool}, ...],
     "by_scenario": [{"scenario": {"cloth": "pink", "basket": "left"},
                      "label": "cloth=pink, basket=left", "success": int, "total": int}, ...],
     "success": int, "total": int}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

ALL = "all"  # the row of every scenario together


class EvaluationError(ValueError):
    """An evaluation.json that cannot be read (one line, naming the file and the field)."""


@dataclass
class Count:
    success: int
    total: int

    def cell(self) -> str:
        return f"{self.success}/{self.total} ({round(100 * self.success / self.total)} %)" if self.total else "0/0"

    @property
    def rate(self) -> float:
        return self.success / self.total if self.total else 0.0


@dataclass
class Evaluation:
    path: Path
    checkpoint: str
    task: str
    scenarios: dict[str, Count]  # label -> count, in the file's order
    overall: Count


def _field(data: dict, key: str, kind: type, where: str) -> Any:
    if key not in data:
        raise EvaluationError(f"{where}: {key}: missing")
    value = data[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise EvaluationError(f"{where}: {key}: {value!r} is not {'a whole number' if kind is int else kind.__name__}")
    return value


def _count(data: dict, where: str) -> Count:
    success, total = _field(data, "success", int, where), _field(data, "total", int, where)
    if not 0 <= success <= total:
        raise EvaluationError(f"{where}: success {success} is not within [0, total {total}]")
    return Count(success, total)


def label(scenario: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in scenario.items()) or "-"


def read_evaluation(path: Path) -> Evaluation:
    try:
        data = json.loads(Path(path).read_text())
    except OSError as err:
        raise EvaluationError(f"{path}: {err.strerror or err}") from None
    except ValueError as err:
        raise EvaluationError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise EvaluationError(f"{path}: an object is needed")
    where = str(path)
    scenarios: dict[str, Count] = {}
    for k, row in enumerate(_field(data, "by_scenario", list, where)):
        at = f"{where}: by_scenario[{k}]"
        if not isinstance(row, dict):
            raise EvaluationError(f"{at}: an object is needed")
        name = row.get("label") if isinstance(row.get("label"), str) and row.get("label") else \
            label(_field(row, "scenario", dict, at))
        scenarios[name] = _count(row, at)
    overall = _count(data, where)
    if scenarios and sum(c.total for c in scenarios.values()) != overall.total:
        raise EvaluationError(f"{where}: by_scenario's totals add up to {sum(c.total for c in scenarios.values())}, "
                              f"not total {overall.total}")
    return Evaluation(Path(path), _field(data, "checkpoint", str, where), _field(data, "task", str, where),
                      scenarios, overall)


@dataclass
class Summary:
    variants: list[str]
    rows: list[tuple[str, list[Optional[Count]]]]  # (scenario label or ALL, a count per variant)
    evaluations: dict[str, Evaluation]
    no_plot: str = ""  # why there is no success.png, when there is none

    def markdown(self, title: str) -> str:
        lines = [f"# {title}: success by scenario", "",
                 "| scenario | " + " | ".join(self.variants) + " |", "|---" * (len(self.variants) + 1) + "|"]
        for name, counts in self.rows:
            shown = f"**{name}**" if name == ALL else name
            lines.append(f"| {shown} | " + " | ".join(c.cell() if c else "-" for c in counts) + " |")
        lines += ["", "Each cell: successful rollouts / rollouts (success rate). From each variant's evaluation.json:", ""]
        lines += [f"- {v}: {e.path} (checkpoint {e.checkpoint})" for v, e in self.evaluations.items()]
        return "\n".join(lines) + "\n"


def summarize(evaluations: dict[str, Evaluation]) -> Summary:
    variants = list(evaluations)
    labels: list[str] = []
    for e in evaluations.values():
        labels += [name for name in e.scenarios if name not in labels]
    rows = [(name, [e.scenarios.get(name) for e in evaluations.values()]) for name in labels]
    rows.append((ALL, [e.overall for e in evaluations.values()]))
    return Summary(variants, rows, evaluations)


def plot(summary: Summary, title: str, path: Path) -> None:
    """Grouped bars: one group per scenario (and all), one bar per variant, its height the
    success rate, labelled success/total."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = len(summary.rows)
    n = max(len(summary.variants), 1)
    width = 0.8 / n
    fig = Figure(figsize=(max(6.0, 1.5 * groups + 2), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for k, variant in enumerate(summary.variants):
        xs = [g + (k - (n - 1) / 2) * width for g in range(groups)]
        counts = [row[1][k] for row in summary.rows]
        bars = ax.bar(xs, [100 * c.rate if c else 0 for c in counts], width, label=variant)
        ax.bar_label(bars, labels=[f"{c.success}/{c.total}" if c else "" for c in counts], fontsize=7, padding=1)
    ax.set_xticks(range(groups), [name for name, _ in summary.rows], rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 110)
    ax.set_ylabel("success (%)")
    ax.set_title(f"{title}: success by scenario")
    ax.legend(fontsize=8, loc="upper right")
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    os.replace(tmp, path)


def write(evaluation_files: dict[str, Path], title: str, table: Path, figure: Path) -> Optional[Summary]:
    """results.md and success.png from the variants' evaluation.json files that exist (None,
    and nothing written, when none does). A malformed file raises EvaluationError."""
    found = {v: read_evaluation(p) for v, p in evaluation_files.items() if p.is_file()}
    if not found:
        return None
    summary = summarize(found)
    try:
        plot(summary, title, figure)
        shown = f"![success by scenario]({figure.name})"
    except ImportError:  # matplotlib comes with the policy extra
        summary.no_plot = "no plot: matplotlib is not installed (pip install 'modpack[policy]')"
        shown = summary.no_plot
    tmp = table.with_name(table.name + ".tmp")
    tmp.write_text(summary.markdown(title) + f"\n{shown}\n")
    os.replace(tmp, table)
    return summary
