"""The evaluation of a deploy run: success by scenario, as the paper reports it.

Each rollout the recorder committed in simulation carries the task's verdict (`sim.success`,
from the task's own success check when the episode ended) and its scenario (cloth colour x
basket side; shelf); on a robot, the outcome the operator gave it, in one row. `evaluate` counts them per scenario in the order of the task's rollout table,
`write` saves `evaluation.json` and `success.png` (a bar per scenario) in the output folder.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

from modpack.datasets.reader import Dataset, DatasetError
from modpack.tasks.base import Scenario


def evaluate(rollouts: Path, names: list[str], task: str, checkpoint: str,
             order: Optional[list[dict]] = None) -> dict:
    """The evaluation of the episodes `names` of the rollouts dataset (a run's own)."""
    episodes = []
    dataset = Dataset(rollouts)
    for name in names:
        try:
            ep = dataset.episode(name)
            sim = ep.attrs.get("sim") or {}
            committed = ep.committed
        except DatasetError:
            continue
        if not committed or ep.outcome == "discard":
            continue
        # a simulated task's own check; with a person at the robot, the outcome they gave; an
        # unattended rollout of a world without a task check has no verdict (None: not counted)
        if sim:
            success = bool(sim.get("success"))
        elif ep.attrs.get("stopped_by") == "operator" and ep.outcome in ("success", "failure"):
            success = ep.outcome == "success"
        else:
            success = None
        episodes.append({"episode": name, "seed": sim.get("seed"), "scenario": dict(sim.get("scenario") or {}),
                         "success": success, "stopped_by": ep.attrs.get("stopped_by", ""),
                         "duration_s": ep.attrs.get("duration_s")})
    rows: list[dict] = []
    for scenario in order or []:
        rows.append({"scenario": dict(scenario), "label": Scenario.from_dict(scenario).label, "success": 0, "total": 0})
    judged = [ep for ep in episodes if ep["success"] is not None]
    for ep in judged:
        row = next((r for r in rows if r["scenario"] == ep["scenario"]), None)
        if row is None:
            row = {"scenario": ep["scenario"], "label": Scenario.from_dict(ep["scenario"]).label, "success": 0, "total": 0}
            rows.append(row)
        row["total"] += 1
        row["success"] += int(ep["success"])
    return {"checkpoint": checkpoint, "task": task, "episodes": episodes,
            "by_scenario": [r for r in rows if r["total"]],
            "success": sum(int(e["success"]) for e in judged), "total": len(judged),
            "unjudged": len(episodes) - len(judged)}


def write(result: dict, out: Path) -> tuple[Path, Path]:
    """evaluation.json and success.png in `out`, both written whole or not at all."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "evaluation.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(path)
    return path, plot(result, out / "success.png")


def plot(result: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["by_scenario"]
    labels = [r["label"].replace(", ", "\n") for r in rows] + ["all"]
    rates = [r["success"] / r["total"] for r in rows] + [result["success"] / max(1, result["total"])]
    counts = [f"{r['success']}/{r['total']}" for r in rows] + [f"{result['success']}/{result['total']}"]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(labels), 3.2), dpi=120)
    bars = ax.bar(range(len(labels)), [100 * r for r in rates], color=["#4c72b0"] * len(rows) + ["#333333"])
    for bar, text in zip(bars, counts):
        ax.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 2, text, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(labels)), labels, fontsize=8)
    ax.set_ylim(0, 110)
    ax.set_ylabel("success (%)")
    source = str(result["checkpoint"])  # a checkpoint's run folder, or what a replay played back
    name = source if source.startswith("replay") else (Path(source).parent.name or source)
    ax.set_title(f"{result['task']}: {name}", fontsize=9)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path
