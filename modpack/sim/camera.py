"""A synthetic camera for the kinematic follower: a fixed textured scene seen through a
window that pans with the camera's yaw and pitch, with a frame counter bar, so a viewer
(and a test) can tell that frames move with the head and arrive in order."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=8)
def _scene(width: int, height: int, seed: int) -> np.ndarray:
    """A scene twice the image size: colour gradients, a grid and some noise (read-only)."""
    rng = np.random.default_rng(seed)
    h, w = 2 * height, 2 * width
    y, x = np.mgrid[0:h, 0:w]
    scene = np.empty((h, w, 3), np.uint8)
    scene[..., 0] = (x * 255 // w).astype(np.uint8)
    scene[..., 1] = (y * 255 // h).astype(np.uint8)
    scene[..., 2] = 128
    scene[(x % 64 < 2) | (y % 64 < 2)] = 255
    scene = np.clip(scene.astype(np.int16) + rng.integers(-8, 9, scene.shape), 0, 255).astype(np.uint8)
    scene.flags.writeable = False
    return scene


@lru_cache(maxsize=8)
def _depth_scene(width: int, height: int) -> np.ndarray:
    """Depth of the same scene (uint16 mm): a floor that recedes towards the top of the view
    (0.5 m at the bottom to 4 m at the top), with a box 0.8 m away in the middle (read-only)."""
    h, w = 2 * height, 2 * width
    y, x = np.mgrid[0:h, 0:w]
    depth = (4000 - 3500 * y / (h - 1)).astype(np.uint16)
    box = (np.abs(x - w / 2) < w / 8) & (np.abs(y - h / 2) < h / 8)
    depth[box] = 800
    depth.flags.writeable = False
    return depth


class SyntheticCamera:
    PIXELS_PER_RAD = 300.0

    def __init__(self, width: int, height: int, seed: int = 0, depth: bool = False):
        self.width, self.height = width, height
        self.scene = _scene(width, height, seed)
        self.depth = depth
        self.depth_scene = _depth_scene(width, height) if depth else None
        self.frames = 0

    def _window(self, yaw: float, pitch: float) -> tuple[int, int]:
        cx = int(np.clip(self.width / 2 + yaw * self.PIXELS_PER_RAD, 0, self.width))
        cy = int(np.clip(self.height / 2 - pitch * self.PIXELS_PER_RAD, 0, self.height))
        return cx, cy

    def render_depth(self, yaw: float, pitch: float) -> np.ndarray:
        """An HxW uint16 depth image (mm) looking at (yaw, pitch) rad, the RGB image's window."""
        cx, cy = self._window(yaw, pitch)
        return self.depth_scene[cy : cy + self.height, cx : cx + self.width].copy()

    def render(self, yaw: float, pitch: float) -> np.ndarray:
        """An HxWx3 uint8 image looking at (yaw, pitch) rad."""
        cx, cy = self._window(yaw, pitch)
        image = self.scene[cy : cy + self.height, cx : cx + self.width].copy()
        self.frames += 1
        bar = (self.frames * 7) % self.width
        image[-6:, bar : bar + 20] = (255, 0, 0)
        return image
