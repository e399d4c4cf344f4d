"""Scale-out on torch's own engine: under `torchrun` (WORLD_SIZE > 1) each process joins the
process group (NCCL on GPUs, gloo on CPUs), takes its share of every global batch
(data.GlobalBatches) and DistributedDataParallel averages the gradients. Process 0 alone
logs, validates and writes checkpoints."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from modpack.policy.errors import PolicyError


@dataclass(frozen=True)
class Processes:
    rank: int
    world: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0


def resolve_device(name: str) -> torch.device:
    """`device=`: auto (CUDA when present, else the CPU), cpu, cuda, cuda:N."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise PolicyError(f"device: '{name}' is not a torch device (auto, cpu, cuda, cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise PolicyError(f"device={name}, but torch sees no CUDA device here (device=auto uses the CPU)")
    if device.type not in ("cpu", "cuda"):
        raise PolicyError(f"device: '{name}' is not supported (auto, cpu, cuda, cuda:N)")
    return device


def setup(device_name: str) -> Processes:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    device = resolve_device(device_name)
    if world <= 1:
        return Processes(0, 1, device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Processes(rank, world, device)


def mean(value: torch.Tensor, procs: Processes) -> float:
    """The mean of a scalar over all processes (each process's mean of its equal share)."""
    if procs.world == 1:
        return float(value.detach())
    v = value.detach().float().reshape(1).clone()
    dist.all_reduce(v)
    return float(v) / procs.world


def barrier(procs: Processes) -> None:
    if procs.world > 1:
        dist.barrier()


def teardown(procs: Processes) -> None:
    if procs.world > 1 and dist.is_initialized():
        dist.destroy_process_group()
