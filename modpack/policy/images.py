"""Camera frames as the image encoder takes them, the same in training and in deploy.

Two steps. `square`: the centred square of the frame's short side, resized to the stored side
(policy.image_size / CROP), as uint8 channels: RGB as it is, depth (uint16 mm) mapped to
[0, 255] over [0, policy.depth_max] (one channel; `crop` repeats it over three). This is what
the frame cache keeps, so a frame is decoded and resized once per training run. `crop`: a
square of policy.image_size (a random one while training, the centred one otherwise), and
while training a brightness and contrast jitter of RGB. Output uint8 3 x S x S (the model
normalises on its own device).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F

CROP = 0.9  # side of the training crop, as a share of the stored square
JITTER = 0.1  # brightness and contrast, +- this share


def stored_side(image_size: int) -> int:
    return int(math.ceil(image_size / CROP))


def square(frame: np.ndarray, kind: str, side: int, depth_max_m: float) -> np.ndarray:
    """A recorded frame (H x W x 3 uint8, or H x W uint16 mm) -> uint8 C x side x side."""
    if kind == "depth":
        x = torch.from_numpy(np.asarray(frame, np.float32))[None] / (1000.0 * depth_max_m)
        x = x.clamp_(0, 1)
    else:
        x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float() / 255.0
    _, h, w = x.shape
    s = min(h, w)
    x = x[:, (h - s) // 2:(h - s) // 2 + s, (w - s) // 2:(w - s) // 2 + s]
    x = F.interpolate(x[None], size=(side, side), mode="bilinear", antialias=True, align_corners=False)[0]
    return (x.clamp_(0, 1) * 255).round_().to(torch.uint8).numpy()


def crop(stored: np.ndarray, kind: str, size: int, rng: Optional[np.random.Generator] = None) -> torch.Tensor:
    """A stored square -> uint8 3 x size x size; `rng` given: the training augmentation."""
    x = torch.from_numpy(np.array(stored))  # a copy: the cache is a read-only memory map
    side = x.shape[-1]
    if rng is None:
        top = left = (side - size) // 2
    else:
        top, left = int(rng.integers(0, side - size + 1)), int(rng.integers(0, side - size + 1))
    x = x[:, top:top + size, left:left + size]
    if kind == "depth":
        return x.expand(3, size, size).contiguous()
    if rng is None:
        return x.contiguous()
    brightness, contrast = rng.uniform(-JITTER, JITTER), 1 + rng.uniform(-JITTER, JITTER)
    f = x.float() / 255.0
    mean = f.mean()
    f = (f - mean) * contrast + mean + brightness
    return (f.clamp_(0, 1) * 255).round_().to(torch.uint8)


def preprocess(frame: np.ndarray, kind: str, size: int, depth_max_m: float,
               rng: Optional[np.random.Generator] = None) -> torch.Tensor:
    """One recorded frame -> what the encoder takes (deploy: rng None)."""
    return crop(square(frame, kind, stored_side(size), depth_max_m), kind, size, rng)
