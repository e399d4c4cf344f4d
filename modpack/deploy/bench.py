"""`modpack bench deploy`: what running a policy costs the command stream, on this machine.

The real deploy stack (bridge, policy process, chunk player, recorder) runs twice in one
bench, one rollout each: first with a policy process that does no work after its first chunk
(`FloorPolicy`: the same observations, the first chunk's actions again), the floor; then with
the policy itself. From each: the bridge's and the player's period error, the longest gap in
the command stream as the recorder received it, the chunks, their inference time (observation
to chunk) and the holds. Without --checkpoint the default CPU model (random weights, trained
one step on synthetic episodes: inference costs the same) is made first.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from omegaconf import OmegaConf

from modpack.bus import keys
from modpack.config import compose
from modpack.datasets.reader import Dataset
from modpack.deploy.plan import adopt_trained, plan_deploy, rollouts_name
from modpack.deploy.policy_process import PolicyProcess

FLOOR_TARGET = "modpack.deploy.bench:FloorPolicy"
SMALL_CAMERAS = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
                 for k, v in (("width", 320), ("height", 240), ("rate_hz", 15))]


class FloorPolicy(PolicyProcess):
    """The policy process without its model's cost: the first chunk's actions every time."""

    def infer(self, obs, p):
        if getattr(self, "_first", None) is None:
            self._first = super().infer(obs, p)
        return self._first.copy()


@dataclass
class DeployRun:
    name: str
    bridge_hz: float
    bridge_p50_ms: float
    bridge_p99_ms: float
    player_p99_ms: float
    command_gap_max_ms: float
    chunks: int
    inference_p50_ms: Optional[float]
    inference_p99_ms: Optional[float]
    holds: int
    failures: list[str]  # process: reason, for each process that failed
    stopped_by: str


def default_checkpoint(root: Path, robot: str, task: str) -> Path:
    """The default CPU policy (random weights, one optimiser step) for the robot and task."""
    from modpack.datasets.synthetic_episodes import write_dataset
    from modpack.policy.train import Trainer

    data = root / "data" / task
    write_dataset(data, compose([f"robot={robot}", f"task={task}"]), episodes=2, seconds=2.0)
    cfg = compose([f"robot={robot}", f"task={task}", f"train.dataset={data}", f"train.out={root / 'run'}",
                   "policy.max_steps=1", "policy.workers=0", "policy.batch_size=4"])
    return Trainer(cfg, say=lambda line: None).run().checkpoint


class _NoKeys:
    def keys(self) -> list:
        return []


def run_once(name: str, checkpoint: Path, seconds: float, root: Path, overrides: list[str], port: int,
             policy_process: Optional[str] = None) -> DeployRun:
    from modpack.cli.stages.record import RecorderLink
    from modpack.policy import checkpoint as ckpt_io
    from modpack.runtime.supervisor import Supervisor

    header = ckpt_io.header(str(checkpoint))
    trained = OmegaConf.create(header["config"])
    user = [f"record.root={root / name}", "episodes=1", f"duration={seconds}", "dashboard=false",
            f"bus.listen=[tcp/127.0.0.1:{port}]", *overrides]
    if policy_process:
        user.append(f"deploy.policy_process={policy_process}")
    cfg = compose([f"robot={trained.robot.name}", f"task={trained.task.name}", *user])
    adopt_trained(cfg, trained, user)
    cfg.deploy.checkpoint = header["path"]
    link = RecorderLink(_NoKeys())
    report = Supervisor(cfg, plan_deploy(cfg, header["path"]), on_tick=link.tick).run(None)
    return _figures(name, report, root / name / rollouts_name(cfg))


def _figures(name: str, report, rollouts: Path) -> DeployRun:
    stats = report.stats
    bridge, player = stats.get("bridge"), stats.get("player")
    gap = float("nan")
    chunks, inference, holds = 0, np.zeros(0), 0
    episodes = Dataset(rollouts).episodes(committed_only=True) if rollouts.exists() else []
    if episodes:
        ep = episodes[-1]
        sent = ep.read(keys.command_stream(_first_group(ep)), ["recv"])["recv"]
        gap = float(np.diff(sent).max() * 1e3) if len(sent) > 1 else float("nan")
        if "deploy/chunk" in ep.streams:
            data = ep.read("deploy/chunk", ["inference_ms", "stop"])
            inference = np.asarray([ms for ms, stop in zip(data["inference_ms"], data["stop"]) if not stop], float)
            chunks = len(inference)
        if "deploy/player" in ep.streams:
            holds = int(np.max(ep.read("deploy/player", ["holds"])["holds"]))
    return DeployRun(
        name=name, bridge_hz=bridge.rate_hz if bridge else float("nan"),
        bridge_p50_ms=bridge.period_err_p50_ms if bridge else float("nan"),
        bridge_p99_ms=bridge.period_err_p99_ms if bridge else float("nan"),
        player_p99_ms=player.period_err_p99_ms if player else float("nan"), command_gap_max_ms=gap, chunks=chunks,
        inference_p50_ms=float(np.median(inference)) if chunks else None,
        inference_p99_ms=float(np.percentile(inference, 99)) if chunks else None,
        holds=holds, failures=[f"{f.process}: {f.reason}" for f in report.failures], stopped_by=report.stopped_by)


def _first_group(ep) -> str:
    return next(s.split("/", 1)[1] for s in ep.streams if s.startswith("cmd/") and s != keys.BASE_COMMAND)


def bench_deploy(seconds: float, overrides: list[str], checkpoint: Optional[Path], port: Callable[[], int],
                 progress: Callable[[str], None] = lambda what: None) -> list[DeployRun]:
    root = Path(tempfile.mkdtemp(prefix="modpack-bench-deploy-"))
    try:
        if checkpoint is None:
            progress("making the default CPU policy (random weights, one step on synthetic episodes)")
            checkpoint = default_checkpoint(root, "arx5", "cloth")
        progress(f"the floor: the deploy stack with a policy that does no work, one {seconds:g} s rollout")
        floor = run_once("floor", checkpoint, seconds, root, overrides, port(), FLOOR_TARGET)
        progress(f"the policy: the same stack with the policy, one {seconds:g} s rollout")
        real = run_once("policy", checkpoint, seconds, root, overrides, port())
        return [floor, real]
    finally:
        shutil.rmtree(root, ignore_errors=True)
