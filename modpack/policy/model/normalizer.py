"""Normalisation statistics, computed once from the training samples and kept as buffers of
the model (so a checkpoint carries them): actions to [-1, 1] by their range (what the
diffusion's sample clipping assumes), proprioception and torque to zero mean, unit variance.
A dimension that never varies keeps scale 1, so it is shifted, never divided by zero."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

MIN_SPREAD = 1e-4


class RangeNormalizer(nn.Module):
    """x -> 2 (x - lo) / (hi - lo) - 1, per dimension."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("lo", torch.full((dim,), -1.0))
        self.register_buffer("hi", torch.full((dim,), 1.0))

    def fit(self, values: np.ndarray) -> "RangeNormalizer":
        v = np.asarray(values, np.float64).reshape(-1, self.lo.numel())
        lo, hi = v.min(axis=0), v.max(axis=0)
        flat = hi - lo < MIN_SPREAD
        lo, hi = np.where(flat, lo - 1.0, lo), np.where(flat, lo + 1.0, hi)
        self.lo.copy_(torch.as_tensor(lo)), self.hi.copy_(torch.as_tensor(hi))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 2 * (x - self.lo) / (self.hi - self.lo) - 1

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return (x + 1) / 2 * (self.hi - self.lo) + self.lo

    def stats(self) -> dict:
        return {"min": self.lo.tolist(), "max": self.hi.tolist()}


class StandardNormalizer(nn.Module):
    """x -> (x - mean) / std, per dimension (the trailing one)."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, values: np.ndarray) -> "StandardNormalizer":
        if self.mean.numel() == 0:
            return self
        v = np.asarray(values, np.float64).reshape(-1, self.mean.numel())
        std = v.std(axis=0)
        self.mean.copy_(torch.as_tensor(v.mean(axis=0))), self.std.copy_(torch.as_tensor(np.where(std < MIN_SPREAD, 1.0, std)))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def stats(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}
