"""`modpack train`: a diffusion policy from recorded episodes.

AdamW with a warm-up and cosine schedule, EMA weights (validated, saved and deployed), the
global gradient norm clipped, bfloat16 autocast on CUDA. Each epoch: the validation loss and
the action error of DDIM samples on held-out episodes, TensorBoard scalars, and (every
policy.checkpoint_every epochs and at the end) a checkpoint. Under torchrun the same loop
runs in every process (distributed.py).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch
from omegaconf import OmegaConf

from modpack.policy import checkpoint, distributed
from modpack.policy.data import GlobalBatches, SampleDataset, TrainingData, default_workers, loader
from modpack.policy.frames import FrameCache
from modpack.policy.errors import PolicyError
from modpack.policy.model.policy import DiffusionPolicy, PolicyShape, check_policy_config, model_fields
from modpack.policy.model.vit import resolve_encoder


def default_run_dir(cfg) -> Path:
    from modpack.paths import data_home

    return data_home() / "runs" / f"{cfg.task.name}-{cfg.policy.name}"


def run_dir(cfg) -> Path:
    return Path(cfg.train.out).expanduser() if cfg.train.out else default_run_dir(cfg)


def dataset_path(cfg) -> Path:
    from modpack.recording import layout

    if cfg.train.dataset:
        return Path(cfg.train.dataset).expanduser()
    return layout.dataset_dir(cfg.record.root if cfg.record else None, cfg.task.name)


def policy_shape(data: TrainingData, cfg, device: torch.device) -> PolicyShape:
    return PolicyShape.for_spec(data.spec, cfg.policy, device.type, int(data.split.train[0].proprio.shape[1]),
                                *data.torque_shape)


class Ema:
    """EMA of the weights with a warm-up (decay min(ema_decay, (1 + step) / (10 + step)))."""

    def __init__(self, model: torch.nn.Module, decay: float):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.decay = decay

    @torch.no_grad()
    def update(self, model: torch.nn.Module, step: int) -> None:
        d = min(self.decay, (1 + step) / (10 + step))
        for e, p in zip(self.model.parameters(), model.parameters()):
            e.lerp_(p.detach(), 1 - d)
        for e, b in zip(self.model.buffers(), model.buffers()):
            e.copy_(b)


def schedule(warmup: int, total: int) -> Callable[[int], float]:
    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / max(1, warmup)
        progress = (step - warmup) / max(1, total - warmup)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return factor


@dataclass
class EpochReport:
    epoch: int
    step: int
    train_loss: float
    val_loss: Optional[float]
    action_error: Optional[float]  # mean absolute error of DDIM-sampled actions, in the robot's units
    samples_per_s: float
    lr: float


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Optional[Path]
    epochs: list[EpochReport] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)  # every step's global training loss
    model: Optional[DiffusionPolicy] = None  # the EMA policy (what the checkpoint holds)
    main: bool = True  # process 0 (the one that writes; under torchrun the others only train)


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


class Trainer:
    def __init__(self, cfg, say: Callable[[str], None] = print, progress=None):
        self.cfg, self.say, self.progress = cfg, say, progress

    def run(self) -> TrainResult:
        cfg, p = self.cfg, self.cfg.policy
        procs = distributed.setup(str(cfg.device))
        say = self.say if procs.main else (lambda line: None)
        try:
            return self._run(cfg, p, procs, say)
        finally:
            distributed.teardown(procs)

    def _run(self, cfg, p, procs, say) -> TrainResult:
        resolve_encoder(str(p.vision_encoder), procs.device.type)  # a bad policy fails before any reading
        check_policy_config(p)
        out = run_dir(cfg)
        existing = checkpoint.latest(out)
        if existing and not cfg.resume:
            raise PolicyError(f"{out} already holds a run (latest.pt): resume=true continues it, "
                              f"or set train.out to another folder")
        if cfg.resume and not existing:
            raise PolicyError(f"resume=true, but {out} holds no latest.pt to continue")
        path = dataset_path(cfg)
        ckpt = checkpoint.load(existing) if cfg.resume else None
        # a resumed run keeps its split: episodes recorded since stay out of it
        data = TrainingData(path, cfg, split=ckpt.get("episodes") if ckpt else None)
        if data.relabelled:
            say(f"resume: left out, their outcome outside policy.outcomes now (the schedule shortens with the "
                f"epochs): {', '.join(data.relabelled)}")
        usable = sum(len(s.usable_indices()) for s in data.split.train)
        spanning = sum(len(s) for s in data.split.train) - usable
        jumps = sum(s.jumps for s in data.split.train + data.split.val)
        say(f"dataset {path}: {len(data.split.train)} training and {len(data.split.val)} validation episodes, "
            f"{usable} training samples at {data.spec.rate_hz:g} Hz"
            + (f" ({spanning} left out: they span one of the recordings' {jumps} odometry jumps)" if jumps else ""))
        shape = policy_shape(data, cfg, procs.device)
        torch.manual_seed(int(p.seed))
        policy = DiffusionPolicy(shape, p, p.encoder_weights, say=say)
        data.fit_normalisers(policy)
        policy.to(procs.device)

        workers = default_workers() if p.workers is None else int(p.workers)
        train_set = SampleDataset(data.split.train, data.spec, self._frames(path, data.split.train, data, shape, workers, say),
                                  shape.image_size, int(p.num_train_timesteps), bool(p.augment), int(p.seed))
        batches = GlobalBatches(len(train_set), int(p.batch_size), int(p.seed), procs.rank, procs.world)
        if len(batches) == 0:
            raise PolicyError(f"policy.batch_size ({p.batch_size}) is larger than the {len(train_set)} training samples")
        steps_per_epoch = len(batches)
        total = int(p.max_steps) if p.max_steps else steps_per_epoch * int(p.epochs)
        total = min(total, steps_per_epoch * int(p.epochs))

        opt = torch.optim.AdamW(policy.parameters(), lr=float(p.lr), weight_decay=float(p.weight_decay), betas=(0.9, 0.95))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule(int(p.warmup_steps), total))
        ema = Ema(policy, float(p.ema_decay))
        epoch0, step = 0, 0
        if ckpt is not None:
            trained = checkpoint.config_of(ckpt).policy
            # the base action's reference changes what every target means (the normaliser fitted on them too)
            then = {**ckpt["shape"], **model_fields(trained), "base_anchor": str(trained.get("base_anchor", "state"))}
            now = {**shape.to_dict(), **model_fields(p), "base_anchor": str(p.base_anchor)}
            if then != now:
                raise PolicyError(f"resume=true: {existing} was trained with other inputs or model size "
                                  f"({_shape_difference(then, now)}); set train.out to start another run")
            checkpoint.check_matches(ckpt, cfg.robot.name, data.spec.layout(), "the dataset and config")
            policy.load_state_dict(ckpt["raw_model"])
            ema.model.load_state_dict(ckpt["model"])
            opt.load_state_dict(ckpt["optimizer"])
            sched.load_state_dict(ckpt["scheduler"])
            epoch0, step = int(ckpt["epoch"]) + 1, int(ckpt["step"])
            if epoch0 >= int(p.epochs) or step >= total:
                say(f"{existing} finished already (epoch {epoch0}, step {step}): raise policy.epochs "
                    f"or policy.max_steps to train on")
                return TrainResult(out, existing, main=procs.main, model=ema.model)
            say(f"resumed {existing} after epoch {epoch0}, step {step} (the learning-rate schedule goes on as it was)")
        model = policy
        if procs.world > 1:
            model = torch.nn.parallel.DistributedDataParallel(
                policy, device_ids=[procs.device.index] if procs.device.type == "cuda" else None)
        amp = procs.device.type == "cuda" and bool(cfg.train.amp)
        result = TrainResult(out, None, main=procs.main)
        writer = None
        if procs.main:
            out.mkdir(parents=True, exist_ok=True)
            (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(out / "tensorboard"))
        batches_loader = loader(train_set, batches, workers)
        val_set = SampleDataset(data.split.val, data.spec, self._frames(path, data.split.val, data, shape, workers, say),
                                shape.image_size, int(p.num_train_timesteps), False, int(p.seed))
        task = (self.progress.add_task(f"epoch {epoch0 + 1}/{p.epochs}", total=total, completed=step, loss=float("nan"),
                                       lr=float(sched.get_last_lr()[0]), rate=0.0)
                if (self.progress and procs.main) else None)
        try:
            for epoch in range(epoch0, int(p.epochs)):
                if step >= total:
                    break
                batches.set_epoch(epoch)
                model.train()
                losses, t0, seen = [], time.perf_counter(), 0
                for batch in batches_loader:
                    batch = to_device(batch, procs.device)
                    with torch.autocast(procs.device.type, dtype=torch.bfloat16, enabled=amp):
                        loss = model(batch)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(policy.parameters(), float(p.grad_clip))
                    opt.step()
                    sched.step()
                    ema.update(policy, step)
                    step += 1
                    global_loss = distributed.mean(loss, procs)
                    losses.append(global_loss)
                    result.losses.append(global_loss)
                    seen += int(p.batch_size)
                    rate = seen / max(1e-9, time.perf_counter() - t0)
                    if writer and step % int(cfg.train.log_every) == 0:
                        writer.add_scalar("train/loss", global_loss, step)
                        writer.add_scalar("train/lr", sched.get_last_lr()[0], step)
                        writer.add_scalar("train/samples_per_s", rate, step)
                    if task is not None:
                        self.progress.update(task, completed=step, loss=global_loss, lr=sched.get_last_lr()[0],
                                             rate=rate, description=f"epoch {epoch + 1}/{p.epochs}")
                    if step >= total:
                        break
                report = EpochReport(epoch, step, float(np.mean(losses)) if losses else float("nan"), None, None,
                                     seen / max(1e-9, time.perf_counter() - t0), sched.get_last_lr()[0])
                checkpoint_due = epoch + 1 == int(p.epochs) or step >= total or (epoch + 1) % int(p.checkpoint_every) == 0
                if procs.main:
                    report.val_loss, report.action_error = validate(ema.model, val_set, procs.device, int(p.batch_size),
                                                                    int(p.seed))
                    if writer:
                        writer.add_scalar("epoch/train_loss", report.train_loss, step)
                        if report.val_loss is not None:
                            writer.add_scalar("epoch/val_loss", report.val_loss, step)
                            writer.add_scalar("epoch/action_error", report.action_error, step)
                        writer.flush()
                    if checkpoint_due:
                        result.checkpoint = out / "latest.pt"
                        checkpoint.save(result.checkpoint, {
                            "config": OmegaConf.to_yaml(cfg, resolve=True), "shape": shape.to_dict(),
                            "layout": data.spec.layout(), "robot": str(cfg.robot.name), "task": str(cfg.task.name),
                            "stats": {"action": policy.action_norm.stats(), "proprio": policy.proprio_norm.stats(),
                                      "torque": policy.torque_norm.stats()},
                            "model": ema.model.state_dict(), "raw_model": policy.state_dict(),
                            "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                            "epoch": epoch, "step": step, "code": checkpoint.code_version(),
                            "metrics": {"train_loss": report.train_loss, "val_loss": report.val_loss,
                                        "action_error": report.action_error},
                            "episodes": {"train": [s.name for s in data.split.train], "val": [s.name for s in data.split.val]},
                        })
                    say(epoch_line(report, int(p.epochs), total))
                result.epochs.append(report)
                distributed.barrier(procs)  # process 0's checkpoint is on disk for every process
                if checkpoint_due:
                    result.checkpoint = out / "latest.pt"
        finally:
            if writer:
                writer.close()
        result.model = ema.model
        return result


    def _frames(self, path, samples, data, shape, workers, say) -> FrameCache:
        total = sum(len(data.spec.images) for _ in samples)
        task = None
        if self.progress is not None and total:
            task = self.progress.add_task("decoding frames", total=total, loss=float("nan"), lr=0.0, rate=0.0)
        cache = FrameCache(path, samples, data.spec.images, shape.image_size, float(self.cfg.policy.depth_max), workers,
                           progress=lambda done, n: task is not None and self.progress.update(task, completed=done))
        if task is not None:
            self.progress.remove_task(task)
        if cache.built:
            say(f"decoded the frames of {cache.built} episode x image inputs into {cache.root}")
        return cache


def _shape_difference(a: dict, b: dict) -> str:
    return ", ".join(f"{k} {a.get(k)} -> {b.get(k)}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))


def epoch_line(r: EpochReport, epochs: int, total_steps: int) -> str:
    """`epoch 3/300 (step 306 of 500): ...`: the step count says when a max_steps run ends."""
    val = (f", val loss {r.val_loss:.4f}, action error {r.action_error:.4f}" if r.val_loss is not None
           else ", no validation episodes")
    return (f"epoch {r.epoch + 1}/{epochs} (step {r.step} of {total_steps}): train loss {r.train_loss:.4f}{val}, "
            f"{r.samples_per_s:.1f} samples/s")


@torch.no_grad()
def validate(model: DiffusionPolicy, val_set: SampleDataset, device: torch.device, batch_size: int,
             seed: int) -> tuple[Optional[float], Optional[float]]:
    """(loss with fixed noise over every validation sample, mean absolute action error of DDIM
    samples of the first validation batch); (None, None) without validation episodes."""
    if not len(val_set):
        return None, None
    model.eval()
    losses, weights = [], []
    batches = GlobalBatches(len(val_set), batch_size, seed, shuffle=False)
    error = None
    for k, keys in enumerate(batches):
        batch = to_device(torch.utils.data.default_collate([val_set[key] for key in keys]), device)
        losses.append(float(model.loss(batch)))
        weights.append(len(keys))
        if k == 0:
            gen = torch.Generator(device=device).manual_seed(seed)
            actions = model.sample(batch, generator=gen)
            error = float((actions - batch["action"]).abs().mean())
    return float(np.average(losses, weights=weights)), error
