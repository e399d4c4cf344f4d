"""Policy checkpoints: everything deploy needs in one file, written atomically.

A checkpoint holds the composed config (YAML), the model's shape, the action layout and the
robot it is for, the EMA weights (what is validated and deployed) with the normalisation
statistics inside them (buffers), the raw weights, optimiser and schedule state for
`resume=true`, the epoch and step, the metrics, and the code version (modpack's version, the
git commit, torch's version). It is written to a temporary file in the same folder, flushed
to disk and renamed over the old one, so a crash leaves the previous checkpoint whole.
It is read with `weights_only=True`: a checkpoint runs no code when loaded.
"""

from __future__ import annotations

import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Optional

import torch
from omegaconf import OmegaConf

from modpack.policy.errors import PolicyError

FORMAT = "modpack-policy"
VERSION = 1


def code_version() -> dict:
    from modpack.recording.metadata import git_commit

    try:
        mine = version("modpack")
    except PackageNotFoundError:
        mine = None
    return {"modpack": mine, "commit": git_commit(), "torch": str(torch.__version__)}


def save(path: Path, payload: dict) -> None:
    """Write atomically: temporary file, fsync, rename, fsync of the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save({"format": FORMAT, "version": VERSION, **payload}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def load(path: Path) -> dict:
    """Read a checkpoint; PolicyError (one line) for a missing, damaged or foreign file."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / "latest.pt"
    if not path.is_file():
        raise PolicyError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or damaged zip, a pickle of foreign objects, ...
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:160]
        raise PolicyError(f"checkpoint {path} cannot be read: damaged, truncated or not a checkpoint ({first})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise PolicyError(f"{path} is not a modpack policy checkpoint")
    if int(ckpt.get("version", 0)) > VERSION:
        raise PolicyError(f"{path} was written by a newer modpack (checkpoint format {ckpt['version']}, "
                          f"this one reads {VERSION})")
    missing = [k for k in ("config", "shape", "layout", "robot", "model") if k not in ckpt]
    if missing:
        raise PolicyError(f"checkpoint {path} is incomplete (no {', '.join(missing)})")
    ckpt["path"] = str(path)
    return ckpt


def config_of(ckpt: dict):
    return OmegaConf.create(ckpt["config"])


def describe_layout(robot: str, layout: list[dict]) -> str:
    dims = sum(int(s["dim"]) for s in layout)
    return f"{robot}, {dims}-D action: " + ", ".join(f"{s['name']} {s['dim']}" for s in layout)


def check_matches(ckpt: dict, robot: str, layout: list[dict], what: str = "this config") -> None:
    """A checkpoint is for one robot and one action layout: refuse any other in one line."""
    mine = [(s["name"], int(s["dim"]), s["representation"]) for s in ckpt["layout"]]
    theirs = [(s["name"], int(s["dim"]), s["representation"]) for s in layout]
    if ckpt["robot"] != robot or mine != theirs:
        raise PolicyError(f"checkpoint {Path(ckpt.get('path', '?')).name} is for {describe_layout(ckpt['robot'], ckpt['layout'])}; "
                          f"{what} is {describe_layout(robot, layout)}")


def build_policy(ckpt: dict, weights: str = "model"):
    """The policy a checkpoint holds (its EMA weights by default), in eval mode."""
    from modpack.policy.model.policy import DiffusionPolicy, PolicyShape

    cfg = config_of(ckpt)
    try:
        policy = DiffusionPolicy(PolicyShape.from_dict(ckpt["shape"]), cfg.policy, say=lambda line: None)
        policy.load_state_dict(ckpt[weights])
    except (RuntimeError, KeyError, TypeError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:160]
        raise PolicyError(f"checkpoint {Path(ckpt.get('path', '?')).name} does not fit its own policy config ({first})") from None
    return policy.eval()


def latest(run_dir: Path) -> Optional[Path]:
    p = Path(run_dir) / "latest.pt"
    return p if p.is_file() else None


def header(path: str) -> dict:
    """What deploy composes its config from (config YAML, robot, action layout, shape), without
    the weights; PolicyError as load does. Small enough to send back from a spawned process, so
    the process that supervises a deploy run never imports torch."""
    ckpt = load(Path(path))
    return {"path": ckpt["path"], "config": ckpt["config"], "robot": ckpt["robot"], "layout": ckpt["layout"],
            "shape": ckpt["shape"], "step": ckpt.get("step"), "epoch": ckpt.get("epoch")}
