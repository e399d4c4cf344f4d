"""Which recorded episodes `modpack deploy --replay` plays back, and the config it runs with.

An episode can be replayed when it was committed, kept as a success and recorded in a seeded
simulated world (its `sim` metadata: the seed and the demo split), so the replay starts from
the same world. The run's config is composed for the episode's robot and task with the user's
overrides, and takes from the recording what its actions are tied to (the robot's action
layout, its cameras, the task's observation rate) and its world (the follower backend).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from omegaconf import OmegaConf

from modpack.datasets.reader import Dataset, DatasetError, Episode, resolve_dataset
from modpack.deploy.commands import DeployError
from modpack.deploy.plan import _named, _select, overrides_for
from modpack.recording import layout

#: what the recorded actions are tied to, taken from the recording unless the user sets it
# s a replay's rollout runs past its recording's length and its ramp: the task's success check
# holds (record.success_hold, 2 s) and the replay lags the recording (0.42-0.56 s measured)
SETTLE_S = 5.0
RECORDED = ("robot.action", "robot.cameras", "robot.bridge.backend", "task.obs_rate_hz")


def replayable(ep: Episode) -> bool:
    """Committed, not discarded, and recorded in a seeded simulated world's demo split."""
    sim = ep.attrs.get("sim") or {}
    return (ep.committed and ep.outcome != "discard" and sim.get("seed") is not None
            and sim.get("split", "demo") == "demo")


def episodes_to_replay(where: str, root: str | None = None) -> list[Episode]:
    """An episode folder (whatever its outcome), or every replayable success of a dataset (a
    folder or a task name)."""
    path = Path(where).expanduser()
    if layout.EPISODE_RE.match(path.name) and path.is_dir():
        chosen = [Episode(path)]
        if not replayable(chosen[0]):
            raise DatasetError(f"{path}: only a committed episode recorded in a seeded simulated world "
                               "(its metadata's sim.seed, demo split) can be replayed")
        return chosen
    dataset = Dataset(resolve_dataset(where, root, None))
    chosen = [ep for ep in dataset.episodes(committed_only=True) if replayable(ep) and ep.outcome == "success"]
    if not chosen:
        raise DatasetError(f"{dataset.path} holds no committed success recorded in a seeded simulated world to replay")
    return chosen


def recorded_config(ep: Episode):
    text = ep.attrs.get("config")
    if not text:
        raise DatasetError(f"{ep.name}: its metadata holds no config")
    return OmegaConf.create(text)


def adopt_recorded(cfg, recorded, user: Sequence[str]) -> None:
    """Put what the recorded actions are tied to into `cfg`, unless the user named it."""
    if str(cfg.robot.name) != str(recorded.robot.name) or str(cfg.task.name) != str(recorded.task.name):
        raise DeployError(f"the episode was recorded with robot={recorded.robot.name} task={recorded.task.name}; "
                          "drop the robot and task overrides (a replay runs on the recording's)")
    for key in RECORDED:
        if not _named(user, key) and _select(cfg, key) != _select(recorded, key):
            OmegaConf.update(cfg, key, OmegaConf.select(recorded, key), merge=False)


def check_alike(episodes: Sequence[Episode], first) -> None:
    """Every episode was recorded as the first (`first`: its recorded config) was: the same
    robot and task, and the same RECORDED settings, which the replay adopts from the first
    (a dataset appended to under other settings would otherwise fail mid-run, its robot moving)."""
    for ep in episodes[1:]:
        recorded = recorded_config(ep)
        for key in ("robot.name", "task.name") + RECORDED:
            if _select(recorded, key) != _select(first, key):
                raise DeployError(f"{ep.name} was recorded with a different {key} from {episodes[0].name}: "
                                  "replay it on its own (deploy --replay EPISODE)")


def seeds(episodes: Sequence[Episode]) -> list[tuple[str, int]]:
    """(episode folder, the seed of its world) of each."""
    return [(str(ep.path), int(ep.attrs["sim"]["seed"])) for ep in episodes]


def rollout_duration(episodes: Sequence[Episode], max_episode_s: float, min_ramp_s: float) -> float:
    """s each replay's rollout may run: the longest recording (the task's longest episode where
    one has no duration), the safe start's ramp and SETTLE_S, in whole seconds."""
    longest = max(float(ep.duration_s or max_episode_s) for ep in episodes)
    return float(math.ceil(longest + float(min_ramp_s) + SETTLE_S))
