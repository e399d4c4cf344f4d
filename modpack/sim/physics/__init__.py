"""The MuJoCo physics simulation: the robot built from its URDFs, the task scenes, a
follower backend (`robot.bridge.backend=mujoco`) and the camera renderer process.

MuJoCo picks its OpenGL backend when it is imported, so this package sets one first:
EGL (Mesa's software rasteriser on a machine without a GPU) unless MUJOCO_GL is set.
Import `mujoco` through this package (or after it) wherever frames are rendered.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"] if os.environ["MUJOCO_GL"] in ("egl", "osmesa") else "")
if not os.environ["PYOPENGL_PLATFORM"]:
    del os.environ["PYOPENGL_PLATFORM"]
