"""Recorded episodes as training batches.

`TrainingData` picks the episodes (committed, outcome in policy.outcomes), synchronises each
once (`datasets.samples`: the low-dimensional arrays stay in memory, frames are indices),
splits them by episode into training and validation, and fits the normalisers on the
training part. `SampleDataset` turns one sample into tensors: its frames come from the run's frame cache
(frames.py: decoded once, in DataLoader workers), cropped and augmented in the workers.

Every random draw of a sample (augmentation, the diffusion noise and step) comes from a
generator seeded by (policy.seed, epoch, sample), and `GlobalBatches` cuts each epoch's
permutation into global batches that torchrun's processes share out: so a run gives the same
losses on one process or on several with the same global batch.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from modpack.datasets.reader import Dataset, DatasetError, Episode
from modpack.datasets.samples import EpisodeSamples, ObservationSpec, episode_samples, observation_spec
from modpack.policy import images
from modpack.policy.errors import PolicyError
from modpack.policy.frames import FrameCache


def outcome_name(ep: Episode) -> str:
    return ep.outcome or "none"


@dataclass
class Split:
    train: list[EpisodeSamples]
    val: list[EpisodeSamples]


class TrainingData:
    def __init__(self, path: Path, cfg, progress: Callable[[str], None] = lambda name: None,
                 split: Optional[dict] = None):
        """`split`: {"train": [names], "val": [names]} to keep (a resumed run's), else drawn."""
        self.path = Path(path)
        self.cfg = cfg
        try:
            dataset = Dataset(self.path)
            episodes = dataset.episodes(committed_only=True)
        except DatasetError as err:
            raise PolicyError(str(err)) from None
        wanted = [str(o) for o in cfg.policy.outcomes]
        self.relabelled: list[str] = []  # a resumed split's episodes whose outcome policy.outcomes no longer takes
        chosen = [ep for ep in episodes if outcome_name(ep) in wanted]
        if split is not None:
            names = set(split["train"]) | set(split["val"])
            gone = sorted(names - {ep.name for ep in episodes})
            if gone:
                raise PolicyError(f"{self.path}: the run was trained on {', '.join(gone[:3])}, which the dataset no "
                                  f"longer holds: set train.out to start another run")
            # an episode labelled since (modpack data label ... discard) leaves the resumed run
            self.relabelled = sorted(f"{ep.name} ({outcome_name(ep)})" for ep in episodes
                                     if ep.name in names and outcome_name(ep) not in wanted)
            chosen = [ep for ep in chosen if ep.name in names]
        if not chosen:
            have = sorted({outcome_name(ep) for ep in episodes})
            raise PolicyError(f"{self.path}: no committed episode with an outcome in policy.outcomes={wanted} "
                              f"({len(episodes)} committed; their outcomes: {', '.join(have) or 'none'})")
        try:
            self.spec: ObservationSpec = observation_spec(cfg)
            samples = []
            for ep in chosen:
                samples.append(episode_samples(ep, self.spec))
                progress(ep.name)
        except DatasetError as err:
            raise PolicyError(str(err)) from None
        if split is not None:
            val = set(split["val"])
            self.split = Split([s for s in samples if s.name not in val], [s for s in samples if s.name in val])
            if not self.split.train:
                raise PolicyError(f"{self.path}: every training episode of the resumed run is labelled outside "
                                  f"policy.outcomes={wanted} now ({', '.join(self.relabelled[:3])}): set train.out "
                                  f"to start another run")
        else:
            self.split = split_episodes(samples, float(cfg.policy.val_fraction), int(cfg.policy.seed))
        if not any(len(s.usable_indices()) for s in self.split.train):
            raise PolicyError(f"{self.path}: every training sample spans an odometry jump of its recording's base "
                              f"(a relocalisation): record episodes without one, or label these discard")

    @property
    def torque_shape(self) -> tuple[int, int]:
        """(arms, joints) of the torque input; (0, 0) without one."""
        t = self.split.train[0].torque
        return (t.shape[1], t.shape[3]) if t.size else (0, 0)

    def fit_normalisers(self, policy) -> None:
        """Fit the model's normalisers on the training samples (once, before training)."""
        n_obs, horizon = self.spec.n_obs_steps, self.spec.horizon
        chunks = [s.sample(i, n_obs, horizon)["action"] for s in self.split.train for i in s.usable_indices()]
        policy.action_norm.fit(np.concatenate(chunks))
        policy.proprio_norm.fit(np.concatenate([s.proprio for s in self.split.train]))
        if policy.torque is not None:
            policy.torque_norm.fit(np.concatenate([s.torque.reshape(-1, s.torque.shape[-1]) for s in self.split.train]))


def split_episodes(samples: list[EpisodeSamples], val_fraction: float, seed: int) -> Split:
    """Held-out episodes, never samples of one episode on both sides."""
    order = np.random.default_rng(seed).permutation(len(samples))
    n_val = 0 if len(samples) < 2 or val_fraction <= 0 else max(1, int(round(val_fraction * len(samples))))
    n_val = min(n_val, len(samples) - 1)
    val = sorted(order[:n_val].tolist())
    return Split([samples[i] for i in range(len(samples)) if i not in val], [samples[i] for i in val])


class SampleDataset(torch.utils.data.Dataset):
    """Key (epoch, k) -> sample k's tensors, its random draws seeded by (seed, epoch, k). Frames
    come from the run's FrameCache (decoded once); a worker crops and augments them."""

    def __init__(self, samples: list[EpisodeSamples], spec: ObservationSpec, cache: FrameCache, image_size: int,
                 num_train_timesteps: int, augment: bool, seed: int):
        self.samples, self.spec, self.cache = samples, spec, cache
        self.image_size, self.T, self.augment, self.seed = image_size, num_train_timesteps, augment, seed
        self.index = [(e, int(i)) for e, s in enumerate(samples) for i in s.usable_indices()]  # (no sample across an odometry jump)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key) -> dict[str, torch.Tensor]:
        epoch, k = key if isinstance(key, tuple) else (0, key)
        rng = np.random.default_rng([self.seed, epoch, k])
        e, i = self.index[k]
        s = self.samples[e].sample(i, self.spec.n_obs_steps, self.spec.horizon)
        steps = []
        for row in range(self.spec.n_obs_steps):
            frames = []
            for image in self.spec.images:
                stored = self.cache.get(e, image.name, int(s["frames"][image.name][row]))
                frames.append(images.crop(stored, image.kind, self.image_size, rng if self.augment else None))
            steps.append(torch.stack(frames))
        return {
            "images": torch.stack(steps),
            "proprio": torch.from_numpy(s["proprio"]),
            "torque": torch.from_numpy(s["torque"]),
            "action": torch.from_numpy(s["action"]),
            "noise": torch.from_numpy(rng.standard_normal(s["action"].shape).astype(np.float32)),
            "timestep": torch.tensor(int(rng.integers(0, self.T))),
        }


class GlobalBatches(Sampler):
    """Each epoch: a permutation seeded by (seed, epoch), cut into global batches of
    `batch_size` (the last partial one dropped), of which this process takes its share."""

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world: int = 1, shuffle: bool = True):
        if batch_size % world:
            raise PolicyError(f"policy.batch_size ({batch_size}) must be a multiple of the {world} processes")
        self.n, self.batch, self.seed, self.rank, self.world, self.shuffle = n, batch_size, seed, rank, world, shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n // self.batch if self.shuffle else math.ceil(self.n / self.batch)

    def __iter__(self):
        order = (np.random.default_rng([self.seed, self.epoch]).permutation(self.n) if self.shuffle
                 else np.arange(self.n))
        share = self.batch // self.world
        for b in range(len(self)):
            batch = order[b * self.batch:(b + 1) * self.batch]
            mine = batch[self.rank * share:(self.rank + 1) * share] if self.shuffle else batch[self.rank::self.world]
            yield [(self.epoch, int(k)) for k in mine]


def default_workers() -> int:
    return max(0, min(8, (os.cpu_count() or 1) - 1))


def loader(dataset: SampleDataset, batches: GlobalBatches, workers: Optional[int]) -> DataLoader:
    workers = default_workers() if workers is None else int(workers)
    return DataLoader(dataset, batch_sampler=batches, num_workers=workers, persistent_workers=workers > 0,
                      pin_memory=torch.cuda.is_available(), prefetch_factor=4 if workers else None)
