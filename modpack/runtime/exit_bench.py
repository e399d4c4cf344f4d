"""`modpack bench exit`: what a worker's exit costs, the interpreter's own against exit_now.

Each trial starts a fresh Python that imports what a deploy's policy process holds (torch,
zenoh, MuJoCo, zarr and modpack's deploy and recording code), prints the clock and exits; the
figure is from that print to the process gone. `load` CPU-bound processes run beside it, as a
busy host would (the stop grace a supervisor gives is 5 s whatever the host's load).
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable, Optional

import numpy as np

IMPORTS = """
import sys, time
import torch, numpy, zenoh, mujoco, zarr
import modpack.deploy.policy_process, modpack.recording.recorder
from modpack.runtime.process import exit_now
sys.stdout.write(repr(time.monotonic())); sys.stdout.flush()
"""
WAYS = {"interpreter exit (SystemExit)": "raise SystemExit(0)", "exit_now": "exit_now(0)"}
HOG = "while True: pass"


def exit_seconds(last_line: str) -> float:
    """One trial: seconds from the child's last print to its exit."""
    child = subprocess.Popen([sys.executable, "-c", IMPORTS + last_line], stdout=subprocess.PIPE)
    printed = child.stdout.read()
    child.wait()
    gone = time.monotonic()
    if child.returncode != 0 or not printed:
        raise RuntimeError(f"the trial process failed (exit {child.returncode})")
    return gone - float(printed)


def run(trials: int = 5, load: int = 0, progress: Optional[Callable[[str], None]] = None) -> dict[str, list[float]]:
    """{way: [seconds of each trial]}, with `load` CPU-bound processes running beside."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(load)]
    try:
        out: dict[str, list[float]] = {}
        for way, line in WAYS.items():
            for k in range(trials):
                if progress:
                    progress(f"{way}, trial {k + 1} of {trials}")
                out.setdefault(way, []).append(exit_seconds(line))
        return out
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def summary(times: list[float]) -> tuple[float, float]:
    """(median, max) in ms."""
    return float(np.median(times) * 1000), float(np.max(times) * 1000)
