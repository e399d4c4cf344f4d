"""A recorded episode's actions played back through deploy, in place of a policy.

`modpack deploy --replay EPISODE` runs this process where the policy process would run: the
same observation buffers, the same staleness checks, the same decoder and chunk player. For
each request it answers the chunk a perfect imitation of the episode would give, taken from
the training samples (`datasets.samples.episode_samples`): the chunk of the anchor at the
request's time in the episode (its commands one 1 / rate_hz step apart from there on), the
base segment relative to the recorded base pose
there, made absolute from the base pose observed now, as a trained policy's is (with
`policy.base_anchor=command`, both are the base target commanded: recorded, and sent now).

What it checks: that the robot, from the episode's own seeded world, does what the recorded
commands did once they pass the training data's representation (anchors at task.obs_rate_hz,
chunks of policy.horizon, task.execute executed) and deploy's playback. A demonstration
that fails when replayed so cannot be learned from as recorded, whatever the policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modpack.datasets import interpolate
from modpack.datasets.reader import DatasetError, Episode
from modpack.datasets.samples import episode_samples
from modpack.deploy.messages import PlayerState
from modpack.deploy.policy_process import PolicyProcess


def replay_row(elapsed: float, anchors: np.ndarray) -> int:
    """The episode's anchor `elapsed` s into the replay: the one nearest as far into the
    recording (anchors: the episode's, increasing), held at its end."""
    offsets = np.asarray(anchors, float) - float(anchors[0])
    i = int(np.searchsorted(offsets, elapsed))
    if i >= len(offsets):
        return len(offsets) - 1
    if i > 0 and elapsed - offsets[i - 1] <= offsets[i] - elapsed:
        return i - 1
    return i


def rebase(chunk: np.ndarray, base: slice | None, recorded_pose, observed_pose) -> np.ndarray:
    """The chunk with its base segment (relative to the recorded base pose) made relative to the
    observed pose instead, so decoding it from the observed pose gives the recorded target
    itself (deploy.replay_base=recorded): the odometry-frame command, not re-anchored."""
    if base is None:
        return chunk
    out = np.array(chunk, np.float64)
    absolute = interpolate.absolute_se2(out[:, base], recorded_pose)
    out[:, base] = interpolate.relative_se2(absolute, observed_pose)
    return out


class ReplayProcess(PolicyProcess):
    """Chunks from recorded episodes (options["replay"]: their folders), no network: the run's
    n-th rollout replays the n-th episode (the recorder gives it that episode's world).

    Until the player plays (its safe start), every chunk holds the recording's first action;
    the recording's clock starts at the first request once it plays, so the ramp and the
    first chunk's latency take nothing off the recording's start."""

    def load(self) -> None:
        """Every episode's samples, read before the run starts: reading one during a rollout
        took 2 s of this process on a loaded host, and the observations went stale."""
        paths = [Path(p) for p in self.options.get("replay") or []]
        if not paths:
            raise DatasetError("replay: no recorded episode to play back")
        self.episodes = [episode_samples(Episode(path), self.spec) for path in paths]
        self.order: list[str] = []  # the run's rollouts, in the order they opened
        self.samples = None  # the current rollout's episode
        self.first_obs: float | None = None  # the anchor time of the rollout's first request once playing
        self.recorded_base = str(self.cfg.deploy.replay_base) == "recorded"

    def observation(self):
        """The replay observes only the clock, the base pose and the measured positions."""
        _, anchors, seen, measured = self.observed()
        t_obs = float(anchors[-1])
        return {"t_obs": t_obs, "base_pose": seen.base_pose[-1]}, t_obs, seen.base_pose[-1], measured

    def infer(self, obs: dict, p: PlayerState) -> np.ndarray:
        if p.episode not in self.order:
            self.order.append(p.episode)
            self.samples = self.episodes[min(len(self.order), len(self.episodes)) - 1]
            self.first_obs = None
        if self.first_obs is None and p.phase == "playing":
            self.first_obs = obs["t_obs"]
        if self.first_obs is None:  # the safe start: to the recording's first pose, and hold it
            row, horizon = 0, 1
        else:
            row, horizon = replay_row(obs["t_obs"] - self.first_obs, self.samples.anchors), self.spec.horizon
        chunk = np.asarray(self.samples.sample(row, self.spec.n_obs_steps, horizon)["action"], np.float64)
        if self.recorded_base:
            chunk = rebase(chunk, self.samples.base_slice, self.samples.base_pose[row], obs["base_pose"])
        if len(chunk) < self.spec.horizon:
            chunk = np.repeat(chunk, self.spec.horizon, axis=0)
        return chunk

    def status(self) -> str:
        what = f"replaying {self.samples.name} ({len(self.samples)} anchors); " if self.samples is not None else ""
        return what + super().status()
