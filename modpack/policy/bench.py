"""`modpack bench data` and `modpack bench train`: what feeding, training and sampling the
policy cost on this machine.

data: a dataset's samples per second through the training DataLoader (frames cropped and
augmented, batches collated) with 0, 1, 2 and all worker processes, and the frame cache's
decoding rate (frames read from zarr, JPEG-decoded and squared per second) with the same
workers. Without --dataset it writes a synthetic dataset of the robot's streams at the
cameras' configured size.

train: the optimiser step time and samples per second of the default CPU model at the
configured batch size (inputs of the right shapes, so the figure is the model's, not the
loader's), and the latency of one DDIM chunk (p50, p99) for the default CPU model and for the
paper's size (CLIP ViT-B/16 at 224 px, 8 DiT blocks of 256).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

from modpack.config import compose
from modpack.policy.data import GlobalBatches, SampleDataset, TrainingData, loader
from modpack.policy.frames import FrameCache
from modpack.policy.model.policy import DiffusionPolicy, PolicyShape
from modpack.policy.model.vit import resolve

PAPER = ["policy.vision_encoder=clip_vit_b16", "policy.image_size=224", "policy.n_layer=8", "policy.n_emb=256"]


def worker_counts() -> list[int]:
    return sorted({0, 1, 2, max(0, (os.cpu_count() or 1))})


@dataclass
class DataRow:
    workers: int
    samples_per_s: float
    frames_per_s: float


def bench_data(overrides: list[str], dataset: Optional[Path], batches: int, episodes: int, seconds: float,
               progress: Callable[[str], None] = lambda what: None) -> tuple[dict, list[DataRow]]:
    cfg = compose(overrides)
    tmp = None
    if dataset is None:
        from modpack.datasets.synthetic_episodes import write_dataset

        tmp = tempfile.TemporaryDirectory(prefix="modpack-bench-data-")
        cam = next(iter(cfg.robot.cameras.values()))
        progress(f"writing {episodes} synthetic episodes of {seconds:g} s ({cam.width}x{cam.height} cameras)")
        dataset = write_dataset(Path(tmp.name) / str(cfg.task.name), cfg, episodes, seconds,
                                width=int(cam.width), height=int(cam.height))
    try:
        data = TrainingData(dataset, cfg)
        _, size, _ = resolve(cfg.policy, "cpu")
        rows = []
        for w in worker_counts():
            progress(f"{w} workers: decoding frames")
            with tempfile.TemporaryDirectory(prefix="modpack-bench-frames-") as cache_dir:
                t0 = time.perf_counter()
                cache = FrameCache(dataset, data.split.train, data.spec.images, size, float(cfg.policy.depth_max),
                                   workers=w, root=Path(cache_dir))
                frames = sum(len(v) for v in cache.frames.values())
                decode = frames / (time.perf_counter() - t0)
                progress(f"{w} workers: loading batches")
                ds = SampleDataset(data.split.train, data.spec, cache, size, int(cfg.policy.num_train_timesteps),
                                   True, 0)
                sampler = GlobalBatches(len(ds), int(cfg.policy.batch_size), 0)
                it = iter(loader(ds, sampler, w))
                next(it)  # workers started, first batch through
                t0, n = time.perf_counter(), 0
                for k in range(batches):
                    try:
                        b = next(it)
                    except StopIteration:
                        sampler.set_epoch(k)
                        it = iter(loader(ds, sampler, w))
                        b = next(it)
                    n += len(b["action"])
                rows.append(DataRow(w, n / (time.perf_counter() - t0), decode))
                del it
        info = {"dataset": str(dataset) if tmp is None else "synthetic", "episodes": len(data.split.train),
                "samples": sum(len(s) for s in data.split.train), "images": [i.name for i in data.spec.images],
                "image_size": size, "batch_size": int(cfg.policy.batch_size)}
        return info, rows
    finally:
        if tmp is not None:
            tmp.cleanup()


def _shape(cfg) -> PolicyShape:
    """The CPU policy's shape for `cfg`, its input sizes from the robot config (what a
    recording of it would give: each group's joints and gripper, each torque arm's joints)."""
    from modpack.datasets.samples import observation_spec

    spec = observation_spec(cfg)
    proprio = sum(len(g.joints) + (1 if g.get("gripper") is not None else 0) for g in cfg.robot.groups.values())
    joints = max((len(cfg.robot.groups[s.split("/", 1)[1]].joints) for s in spec.torque), default=0)
    return PolicyShape.for_spec(spec, cfg.policy, "cpu", proprio, len(spec.torque), joints)


def _inputs(shape: PolicyShape, batch: int, timesteps: int = 100) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    s = shape.image_size
    return {"images": torch.randint(0, 255, (batch, shape.n_obs_steps, len(shape.images), 3, s, s), generator=g).to(torch.uint8),
            "proprio": torch.randn(batch, shape.n_obs_steps, shape.proprio_dim, generator=g),
            "torque": torch.randn(batch, shape.n_obs_steps, shape.torque_arms, shape.torque_history, shape.torque_joints, generator=g),
            "action": torch.randn(batch, shape.horizon, shape.action_dim, generator=g),
            "noise": torch.randn(batch, shape.horizon, shape.action_dim, generator=g),
            "timestep": torch.randint(0, timesteps, (batch,), generator=g)}


@dataclass
class ModelRow:
    name: str
    params_m: float
    chunk_p50_ms: float
    chunk_p99_ms: float
    step_ms: Optional[float] = None
    samples_per_s: Optional[float] = None


def _latency(policy: DiffusionPolicy, shape: PolicyShape, chunks: int) -> tuple[float, float]:
    obs = _inputs(shape, 1)
    policy.eval()
    policy.sample(obs)
    times = []
    for _ in range(chunks):
        t0 = time.perf_counter()
        policy.sample(obs)
        times.append(time.perf_counter() - t0)
    return float(np.percentile(times, 50) * 1000), float(np.percentile(times, 99) * 1000)


def bench_train(overrides: list[str], steps: int, chunks: int, paper_chunks: int,
                progress: Callable[[str], None] = lambda what: None) -> list[ModelRow]:
    rows = []
    for name, extra, n_chunks, train in (("default (CPU)", [], chunks, True), ("paper (CLIP ViT-B/16)", PAPER, paper_chunks, False)):
        cfg = compose([*overrides, *extra])
        shape = _shape(cfg)
        encoder = shape.encoder
        torch.manual_seed(0)
        policy = DiffusionPolicy(shape, cfg.policy, say=lambda line: None)
        blocks = f" ({shape.encoder_layers} blocks)" if shape.encoder_layers else ""
        row = ModelRow(f"{name}: {encoder}{blocks} {shape.image_size} px, {len(shape.images)} images x {shape.n_obs_steps} steps, "
                       f"DiT {cfg.policy.n_layer}x{cfg.policy.n_emb}",
                       sum(p.numel() for p in policy.parameters()) / 1e6, 0.0, 0.0)
        if train:
            progress(f"{name}: {steps} training steps at batch {cfg.policy.batch_size}")
            batch = _inputs(shape, int(cfg.policy.batch_size), int(cfg.policy.num_train_timesteps))
            opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)
            policy.train()
            times = []
            for k in range(steps + 1):
                t0 = time.perf_counter()
                loss = policy.loss(batch)
                opt.zero_grad()
                loss.backward()
                opt.step()
                if k:  # the first step allocates
                    times.append(time.perf_counter() - t0)
            row.step_ms = float(np.median(times) * 1000)
            row.samples_per_s = int(cfg.policy.batch_size) / float(np.median(times))
        progress(f"{name}: {n_chunks} DDIM chunks")
        with torch.inference_mode():
            row.chunk_p50_ms, row.chunk_p99_ms = _latency(policy, shape, n_chunks)
        rows.append(row)
    return rows
