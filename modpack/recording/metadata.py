"""What an episode keeps about how it was made: config, calibrations, versions, commit."""

from __future__ import annotations

import platform
import socket
import subprocess
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from omegaconf import OmegaConf

from modpack.runtime import registry
from modpack.runtime.plan import enabled_modules

PACKAGES = ("modpack", "numpy", "zarr", "zarrs", "obstore", "imagecodecs", "eclipse-zenoh", "pin", "mujoco",
            "dynamixel-sdk", "arx5-interface", "hydra-core", "omegaconf", "torch", "avp-stream")


def package_versions() -> dict[str, str | None]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """The project's commit (with "+dirty" for uncommitted changes), or None outside a checkout."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def calibration_files(cfg) -> dict[str, dict]:
    """Every enabled module's calibration files: path, and the text (None when it is missing)."""
    out = {}
    for module in enabled_modules(cfg):
        for path in registry.modules.get(module).calibration_files(cfg):
            path = Path(path)
            try:
                text = path.read_text()
            except OSError:
                text = None
            out[f"{module}:{path.name}"] = {"path": str(path), "text": text}
    return out


def episode_metadata(cfg, streams: list[str], writers: list[str]) -> dict:
    mono, wall = time.monotonic(), time.time()
    return {
        "modpack_episode": 1,
        "state": "recording",
        "task": cfg.task.name if cfg.task else None,
        "task_description": cfg.task.description if cfg.task else "",
        "robot": cfg.robot.name,
        "modules": enabled_modules(cfg),
        "operator": cfg.operator.kind,
        "streams": streams,
        "writers": writers,
        "config": OmegaConf.to_yaml(cfg, resolve=True),
        "calibrations": calibration_files(cfg),
        "versions": package_versions(),
        "git_commit": git_commit(),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        # monotonic -> wall clock: wall = t + wall_clock_offset (the recorder's clocks)
        "wall_clock_offset": wall - mono,
        "started_wall": wall,
        "started_monotonic": mono,
        "outcome": None,
    }
