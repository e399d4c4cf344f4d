"""Offscreen RGB and RGB-D rendering with MuJoCo's public rendering API.

`mujoco.Renderer` draws the scene twice for RGB plus depth (once per buffer); an RGB-D
camera here reads both buffers of one draw, which halves the cost of the head camera.
The depth conversion is OpenGL's perspective projection undone, as MuJoCo's own renderer
does it (reverse-Z: the window depth maps back to metres through znear and zfar).
"""

from __future__ import annotations

import modpack.sim.physics  # noqa: F401  (OpenGL backend before mujoco)

import mujoco
import numpy as np


class OffscreenRenderer:
    """One GL context and framebuffer of a fixed size, drawing any camera of one model."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, max_geom: int = 2000):
        self.model = model
        self.height, self.width = int(height), int(width)
        self.gl = mujoco.GLContext(self.width, self.height)
        self.gl.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reverse-Z: 0 is far (precise far away)
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._depth = np.empty((self.height, self.width), np.float32)
        extent = model.stat.extent
        znear = np.float32(model.vis.map.znear * extent)
        zfar = np.float32(model.vis.map.zfar * extent)
        c = -(zfar + znear) / (zfar - znear)
        dcoef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        self._c = np.float32(-0.5) * c - np.float32(0.5)  # reverse-Z, as mujoco.Renderer
        self._d = np.float32(-0.5) * dcoef

    def render(self, data: mujoco.MjData, camera_id: int, depth: bool = False):
        """(RGB HxWx3 uint8, depth HxW float metres or None) of one camera, from one draw."""
        self.gl.make_current()
        self.camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.context)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self.rect, self.context)
        rgb = np.flipud(self._rgb).copy()
        if not depth:
            return rgb, None
        metres = self._d / (np.flipud(self._depth).astype(np.float64) + self._c)
        return rgb, metres

    def close(self) -> None:
        if self.gl is not None:
            self.gl.make_current()
            self.context.free()
            self.gl.free()
            self.gl = None
