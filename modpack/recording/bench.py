"""`modpack bench record`: the recorder under the issue's load, beside the arms loop.

Load (recording/synthetic.py): four 240x320 RGB cameras and one depth camera at 30 Hz, two
7-DoF joint streams at 500 Hz and two wrench streams at 100 Hz, recorded for `seconds` by the
real recorder processes over the real bus. Beside it, the arms loop (two emulated leader arms
at 500 Hz, `leader.bench.bus_loop`) runs in its own process, beside the load generator with the
recorder and without it, in the same run. Figures: samples the recorder missed, its capacity (how much faster
than real time its writers write), CPU per writer and stream type, storage against raw, and the
arms loop's period-error p99 with the recorder on and off. `codec_table` compares the image
codecs on the same frames (size, encode and decode time, PSNR).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path
from typing import Optional

import numpy as np

from modpack.config.schema import RealtimeConfig
from modpack.runtime.thread_activity import proc_stat_fields

DEFAULT_FIFO = RealtimeConfig().cpu_fifo_priority  # the arms module's SCHED_FIFO priority by default
LOAD = {"cameras": 4, "depth": 1, "joints": 2, "wrenches": 2, "width": 320, "height": 240,
        "camera_hz": 30.0, "joint_hz": 500.0, "wrench_hz": 100.0}
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (s), from /proc."""
    try:
        fields = proc_stat_fields(pid)
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime: fields 14, 15


def _arms_loop(seconds: float, fifo_priority, out) -> None:
    from modpack.leader.bench import bus_loop

    try:
        r = bus_loop("arx5_6dof", 500.0, seconds, busy=False, arms=2, fifo_priority=fifo_priority)
        out.put({"p99_ms": r["period_err_p99_ms"], "p50_ms": r["period_err_p50_ms"], "ticks_per_s": r["ticks_per_s"],
                 "realtime": r["realtime"], "late_wakes": r["late_wakes"], "late_after_stretch": r["late_after_stretch"]})
    except Exception as err:  # reported as a figure that is missing, with the reason
        out.put({"error": f"{type(err).__name__}: {err}"})


def _floor(seconds: float, fifo_priority, out) -> None:
    from modpack.leader.bench import pacer_floor

    try:
        r = pacer_floor(500.0, seconds, False, fifo_priority=fifo_priority)
        out.put({"p99_ms": r["period_err_p99_ms"], "late_wakes": r["late_wakes"]})
    except Exception as err:
        out.put({"error": f"{type(err).__name__}: {err}"})


class ArmsLoopBeside:
    """The arms loop in its own process (at SCHED_FIFO `fifo_priority`, as
    realtime.cpu_fifo_priority; None: the normal class) and, in another, its floor: the same
    pacer with the same requests and no work, at the same time, so that what the machine alone
    does to a sleeping loop (a vCPU its host deschedules, the kernel's own work) shows beside
    the loop's figure."""

    def __init__(self, seconds: float, fifo_priority: Optional[int]):
        ctx = mp.get_context("spawn")
        self.out, self.floor_out = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_arms_loop, args=(seconds, fifo_priority, self.out), name="bench-arms-loop")
        self.floor = ctx.Process(target=_floor, args=(seconds, fifo_priority, self.floor_out), name="bench-floor")
        self.proc.start()
        self.floor.start()

    @property
    def done(self) -> bool:
        return self.proc.exitcode is not None and self.floor.exitcode is not None

    def figures(self, timeout: float) -> dict:
        """The loop's figures, with the floor's as floor_p99_ms and floor_late_wakes."""
        self.proc.join(timeout)
        self.floor.join(10)
        loop = self.out.get(timeout=5) if not self.out.empty() else {"error": "no figures"}
        floor = self.floor_out.get(timeout=5) if not self.floor_out.empty() else {"error": "no floor figures"}
        if "error" in floor and "error" not in loop:
            loop["error"] = floor["error"]
        loop.update({f"floor_{k}": v for k, v in floor.items() if k != "error"})
        return loop


def _config(seconds: float, root: Path, image_codec: str, quality: int, pipeline: str = "zarrs", camera_writers: int = 1):
    from modpack.config import compose

    return compose(["robot=arx5", "task=cloth", f"record.root={root}", "record.settle_time=0.5", "episodes=1",
                    f"duration={seconds}", f"record.image_codec={image_codec}", f"record.image_quality={quality}",
                    f"record.write_pipeline={pipeline}", f"record.camera_writers={camera_writers}",
                    "bus.listen=[tcp/127.0.0.1:0]", "dashboard=false"])


def source_only(seconds: float, root: Path, fifo_priority: Optional[int] = DEFAULT_FIFO) -> dict:
    """The arms loop beside the load generator alone (no recorder): the 'off' case."""
    from modpack.runtime.supervisor import ProcessSpec, Supervisor

    cfg = _config(seconds, root, "jpeg", 95)
    state: dict = {"loop": None}

    def on_tick(sup) -> None:
        if sup.phase == "running" and state["loop"] is None:
            state["loop"] = ArmsLoopBeside(max(1.0, seconds - 2.0), fifo_priority)
        elif state["loop"] is not None and state["loop"].done:
            sup.request_stop("arms loop done")

    Supervisor(cfg, [ProcessSpec("source", "modpack.recording.synthetic:SyntheticStreams", LOAD)],
               on_tick=on_tick).run(duration=seconds + 120)
    return state["loop"].figures(10)


def record_load(seconds: float, root: Path, arms_loop: bool = True, image_codec: str = "jpeg",
                quality: int = 95, fifo_priority: Optional[int] = DEFAULT_FIFO, pipeline: str = "zarrs",
                camera_writers: int = 1) -> dict:
    """Record the load for `seconds` (one episode) beside the arms loop, and measure both;
    `pipeline` is record.write_pipeline, `camera_writers` record.camera_writers."""
    from modpack.datasets.reader import Dataset
    from modpack.recording import layout, synthetic
    from modpack.recording.plan import recorder_specs, writer_assignment
    from modpack.runtime.supervisor import ProcessSpec, Supervisor

    cfg = _config(seconds, root, image_codec, quality, pipeline, camera_writers)
    streams = synthetic.streams(LOAD)
    specs = [ProcessSpec("source", "modpack.recording.synthetic:SyntheticStreams", LOAD)] + recorder_specs(cfg, streams)
    cpu: dict[str, tuple[float, float]] = {}
    loop = {}
    state = {"loop": None, "done": False}

    def on_tick(sup) -> None:
        dataset = root / "cloth"
        recording = (dataset / "episode_000001").is_dir()
        for name, proc in sup.processes.items():
            if recording and name not in cpu and proc.pid:
                cpu[name] = (time.monotonic(), _cpu_seconds(proc.pid))
        if recording and arms_loop and state["loop"] is None:
            state["loop"] = ArmsLoopBeside(max(1.0, seconds - 2.0), fifo_priority)
        if recording and layout.is_committed(dataset / "episode_000001") and not state["done"]:
            state["done"] = True
            for name, proc in sup.processes.items():
                if name in cpu:
                    t0, c0 = cpu[name]
                    cpu[name] = (time.monotonic() - t0, _cpu_seconds(proc.pid) - c0)
            sup.request_stop("episode recorded")

    report = Supervisor(cfg, specs, on_tick=on_tick).run(duration=seconds + 120)
    if state["loop"] is not None:
        loop = state["loop"].figures(seconds + 60)
    if not report.ok:
        raise RuntimeError("; ".join(f"{f.process}: {f.reason}" for f in report.failures))
    ep = Dataset(root / "cloth").episode("1")
    writer_of = {spec.name: w for w, specs in writer_assignment(streams, cfg.record.camera_writers).items() for spec in specs}
    per_stream = {}
    for s in streams:
        h = ep.health(s.name)
        size = layout.disk_bytes(layout.stream_path(ep.path, s.name))
        if not s.name.endswith("/depth") and s.image:
            size -= layout.disk_bytes(layout.stream_path(ep.path, s.name + "/depth"))  # its depth sits inside
        columns = ep.columns(s.name)
        raw = sum(ep.array(s.name, c).nbytes for c in columns if columns[c] != "text")
        per_stream[s.name] = {"rows": ep.rows(s.name), "gaps": h.get("gaps", 0), "rate_hz": h.get("rate_hz"),
                              "disk_bytes": size, "raw_bytes": raw, "flush_s": h.get("flush_s"),
                              "writer": writer_of[s.name]}
    return {"duration_s": ep.duration_s, "streams": per_stream, "cpu": cpu, "arms_loop": loop}


def synthetic_frames(width: int = 320, height: int = 240, frames: int = 30) -> list[np.ndarray]:
    """The kinematic follower's synthetic camera (a pattern with +-8 of per-channel noise)."""
    from modpack.sim.camera import SyntheticCamera

    cam = SyntheticCamera(width, height)
    return [cam.render(0.02 * i, 0.01 * i) for i in range(frames)]


def rendered_frames(width: int = 320, height: int = 240, seeds: int = 4) -> list[np.ndarray]:
    """MuJoCo renders of the cloth task (arx5: head and both wrists), each seed looking ahead
    and down at the counter: what the physics simulation's cameras record (noise-free)."""
    from modpack.config import compose
    from modpack.sim.physics.snapshot import snapshot

    size = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
            for k, v in (("width", width), ("height", height))]
    cfg = compose(["robot=arx5", "task=cloth", "robot.bridge.backend=mujoco", *size])
    return [im for seed in range(seeds) for look in (0.0, 0.6) for im in snapshot(cfg, seed, look).values()]


def codec_table(images: list[np.ndarray]) -> list[dict]:
    """Each image codec on the same frames: size against raw, encode and decode ms per frame,
    PSNR (dB)."""
    from modpack.recording.image_codecs import CODECS

    frames = len(images)
    rows = []
    for name, quality in (("jpeg", 90), ("jpeg", 95), ("jpegxl", 90), ("jpegxl", 95), ("png", 100)):
        codec = CODECS[name](quality=quality)
        t0 = time.perf_counter()
        encoded = [codec._encode(im) for im in images]
        t1 = time.perf_counter()
        decoded = [codec._decode(b) for b in encoded]
        t2 = time.perf_counter()
        err = np.mean([np.mean((d.astype(float) - im) ** 2) for d, im in zip(decoded, images)])
        rows.append({"codec": name, "quality": quality if name != "png" else None,
                     "ratio": sum(len(b) for b in encoded) / sum(im.nbytes for im in images),
                     "encode_ms": (t1 - t0) / frames * 1e3, "decode_ms": (t2 - t1) / frames * 1e3,
                     "psnr_db": float("inf") if err == 0 else 10 * np.log10(255.0 ** 2 / err)})
    return rows
