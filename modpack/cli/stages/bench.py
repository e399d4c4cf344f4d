"""`modpack bench <name>`: measurements that print their figures (not timed tests).

Every bench checks its options before it measures anything (a bad one is one line, exit 2:
`OneLineUsage` for Typer's own checks, `fail`/`user_errors` for the rest), shows its progress
on stderr while it runs (`BenchProgress`: steps done, time left, what runs now) and prints
its figures on stdout at the end."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import numpy as np
import typer
from rich.table import Table

from modpack.cli.common import BenchProgress, OneLineUsage, console, fail, user_errors
from modpack.config.schema import RealtimeConfig
from modpack.runtime.ports import free_tcp_port

# Seconds a step takes besides what it measures (starting processes, building models), or
# in all, from default runs on the 2-core development machine: what the progress line's
# "left" assumes until the first steps have shown how fast this machine is.
BUS_CASE_START_S = 7.5
LEADER_LOOP_START_S, LEADER_COMPUTE_S = 2.0, (2.0, 3.0)
LEADER_HOLD_S = 20.0  # s, the hold from 8 poses (14-20 s an arm here)


def return_delay_line(driver: dict, factory: dict, added_ms: float) -> str:
    """The per-tick cost of the arms loop with Return Delay Time as the driver sets it (0) and
    as the factory ships it (250: 500 us), both from one run of `modpack bench leader` (500 Hz,
    no busy process; `driver` and `factory` are bus_loop's results), and `added_ms`, what the
    factory's delay adds to a tick on real servos (predicted_wire_ms' delay_ms)."""
    read = driver["sync_read"] if factory["sync_read"] == driver["sync_read"] else (
        f"{driver['sync_read']}; with 250: {factory['sync_read']}")
    return (f"Return Delay Time (500 Hz, no busy process, {read}): tick p50 "
            f"{driver['tick_p50_ms']:.3f} ms (sync read {driver['read_p50_ms']:.3f} ms) with 0, as the driver sets it; "
            f"{factory['tick_p50_ms']:.3f} ms (sync read {factory['read_p50_ms']:.3f} ms, p99 tick "
            f"{factory['tick_p99_ms']:.3f} ms, {factory['ticks_per_s']:.0f} ticks/s) with the factory's 250 (500 us "
            f"before each status packet); on real servos it adds {added_ms:.2f} ms a tick")
BASE_STEPS_S = (5.0, 6.0)
IK_S, VIDEO_START_S = 7.0, 5.0
SIM_STEPS_S, SIM_STACK_START_S = (9.0, 11.0, 5.0), 20.0
RECORD_START_S, CODECS_S = 20.0, (3.0, 10.0)  # s: synthetic frames, then MuJoCo renders
DEPLOY_MODEL_S, DEPLOY_START_S = 40.0, 30.0  # s: the default policy made, a deploy run's start and stop


FIFO_DEFAULT = RealtimeConfig().cpu_fifo_priority or -1  # the --fifo-priority options' default: the config's


def _fifo_option(priority: int, bench: str) -> Optional[int]:
    """--fifo-priority: -1 is the normal class, 1 to 98 a SCHED_FIFO priority."""
    if priority == 0:
        raise fail(f"{bench}: --fifo-priority must be 1 to 98, or -1 for the normal class", code=2)
    return None if priority < 0 else priority


def register(app: typer.Typer) -> None:
    bench_app = typer.Typer(cls=OneLineUsage, help="Benchmarks: each shows its progress on stderr and prints its figures.",
                            no_args_is_help=True)

    @bench_app.command("bus")
    def bus(
        seconds: float = typer.Option(5.0, min=0.5, max=600, help="Seconds per paced case and round."),
        rounds: int = typer.Option(3, min=1, max=50, help="Interleaved rounds per case (pooled)."),
        only: Optional[List[str]] = typer.Option(None, "--case", help="Run only the cases whose name contains this (joint, frame, burst; repeatable). Default: all."),
    ) -> None:
        """Bus latency and throughput, modpack beside raw zenoh.

        One-way latency (p50/p99) and throughput of typed pub/sub between
        two processes, beside raw zenoh publishing the same bytes, in one run."""
        from modpack.bus.bench import default_cases, implementations, run_case, summarise

        cases = [c for c in default_cases(seconds) if not only or any(o.lower() in c.name.lower() for o in only)]
        if not cases:
            raise fail(f"bench bus: no case matches --case {' '.join(only)} "
                       f"(cases: {'; '.join(c.name for c in default_cases(seconds))})")
        jobs = [(case, k, impl) for case in cases for k in range(rounds) for impl in implementations(case)]
        runs: dict[tuple[str, str], list] = {}
        with BenchProgress("bench bus", [case.seconds + BUS_CASE_START_S for case, _, _ in jobs], "cases") as progress:
            for case, k, impl in jobs:
                progress(f"{case.name}, {impl}, round {k + 1} of {rounds}")
                try:
                    runs.setdefault((case.name, impl), []).append(run_case(impl, case, free_tcp_port()))
                except RuntimeError as err:
                    raise fail(f"bench bus: {err}", code=1) from None
        results = [summarise(case, impl, runs[(case.name, impl)]) for case in cases for impl in implementations(case)]
        table = Table(title=f"modpack bench bus (two processes, loopback, {rounds} rounds x {seconds:g} s)",
                      title_justify="left")
        for col in ("case", "implementation", "sent", "received", "p50 ms", "p99 ms", "msg/s", "p99 vs raw"):
            table.add_column(col, justify="left" if col in ("case", "implementation") else "right")
        # modpack sends frames through shared memory, so its frame baseline is raw zenoh with shm.
        baseline = {case.name: ("raw zenoh (shm)" if case.payload == "frame" else "raw zenoh (bytes)") for case in cases}
        raw_p99 = {r.case: r.p99_ms for r in results if r.impl == baseline[r.case]}
        for r in results:
            paced = "burst" not in r.case
            ratio = r.p99_ms / raw_p99[r.case] if r.impl == "modpack" and paced else None
            table.add_row(r.case, r.impl, str(r.sent), str(r.received),
                          f"{r.p50_ms:.3f}" if paced else "-", f"{r.p99_ms:.3f}" if paced else "-",
                          f"{r.msgs_per_s:,.0f}", "-" if ratio is None else f"{ratio:.2f}x")
        console.print(table)
        console.print("burst rows: publisher sends as fast as it can; msg/s is what the subscriber took in "
                      "(latency is queueing there, so it is not shown).")

    @bench_app.command("leader")
    def leader(
        seconds: float = typer.Option(5.0, min=1.0, max=600, help="Seconds per paced case."),
        leader_arm: str = typer.Option("arx5_6dof", help="Generated leader arm under leader_arms/."),
        arms: int = typer.Option(2, min=1, max=2, help="Arms per tick, each on its own emulated bus (2: bimanual)."),
        wake_latency_us: int = typer.Option(
            0, min=-1, max=100000,
            help="CPU wake-up latency request (us) held during every case, as the arms module holds "
                 "realtime.cpu_wake_latency_us; -1 makes none, to see what it buys."),
        slice_us: int = typer.Option(
            100, min=-1, max=100000,
            help="Scheduler slice (us) the loop and the emulator ask for, as realtime.cpu_slice_us; -1: none."),
        sync_read: str = typer.Option("auto", help="modules.arms.sync_read: auto, fast or plain."),
        fifo_priority: int = typer.Option(
            FIFO_DEFAULT, min=-1, max=98,
            help="SCHED_FIFO priority of the loop (and of the floor's pacer), as realtime.cpu_fifo_priority; "
                 "-1: the normal class, to see what it buys."),
    ) -> None:
        """The arms loop on the emulated servo bus, at 500 Hz and 1 kHz.

        The full loop (sync read, gravity + haptics, mapping, sync write,
        message encoding), alone and beside a busy process; beside each, the
        floor: the same pacer with no work at all, which is what this machine's
        scheduler gives any sleeping loop; the compute-only tick; how often the
        machine itself stalls a thread that never sleeps; and the wire time the
        same tick needs on real servos."""
        wake = None if wake_latency_us < 0 else wake_latency_us
        slice_req = None if slice_us < 0 else slice_us
        fifo = _fifo_option(fifo_priority, "bench leader")
        if slice_req is not None and slice_req < 100:
            raise fail("bench leader: --slice-us must be at least 100 (the kernel's shortest slice), or -1", code=2)
        import yaml

        from modpack.leader.dxl import SYNC_READ_MODES, MotorsFileError, load_motors
        from modpack.paths import leader_arms_dir

        if sync_read not in SYNC_READ_MODES:
            raise fail(f"bench leader: --sync-read must be auto, fast or plain, not {sync_read!r}", code=2)
        arms_dir = leader_arms_dir()
        if not (arms_dir / leader_arm / "motors.yaml").is_file():
            found = sorted(p.name for p in arms_dir.iterdir() if (p / "motors.yaml").is_file()) if arms_dir.is_dir() else []
            raise fail(f"bench leader: --leader-arm {leader_arm}: no generated leader arm of that name in {arms_dir} "
                       f"(available: {', '.join(found) or 'none'}; `modpack leader generate` makes one)")
        with user_errors(MotorsFileError, OSError, KeyError, TypeError, ValueError, yaml.YAMLError,
                         prefix=f"bench leader: --leader-arm {leader_arm}: "):
            motors = load_motors(arms_dir / leader_arm)
            if not motors.urdf.is_file():
                raise FileNotFoundError(f"{motors.urdf} not found: generate the leader arm again")
        from modpack.leader.bench import bus_loop, compute_tick, hold_summary, host_stalls, pacer_floor, predicted_wire_ms
        from modpack.leader.driver import DriverError

        table = Table(title=f"modpack bench leader ({leader_arm} x {arms}, emulated bus, {seconds:g} s per case; "
                            "times per tick, all arms)",
                      title_justify="left")
        for col in ("rate Hz", "busy process", "ticks/s", "period err p50 ms", "p99 ms", "overruns",
                    "floor p99 ms", "sync read p50 ms", "p99 ms", "sync write p50 ms", "compute p50 ms", "tick p99 ms",
                    "late wakes", "after a stretched tick", "retries"):
            table.add_column(col, justify="right")
        cases = [(rate, busy) for rate in (500.0, 1000.0) for busy in (False, True)]
        computes = ((leader_arm, False), ("rby1m_7dof", True))
        stall_s = 3.0
        weights = [w for _ in cases for w in (seconds, seconds + LEADER_LOOP_START_S)] + [
            seconds + LEADER_LOOP_START_S, *LEADER_COMPUTE_S, stall_s, LEADER_HOLD_S]
        compute = []
        loops = {}
        with BenchProgress("bench leader", weights) as progress:
            for rate, busy in cases:
                beside = ", beside a busy process" if busy else ""
                progress(f"{rate:g} Hz{beside}: the pacer alone (the floor)")
                try:
                    floor = pacer_floor(rate, seconds, busy, wake, slice_req, fifo)
                except RuntimeError as err:
                    raise fail(f"bench leader: {err}", code=1) from None
                progress(f"{rate:g} Hz{beside}: the arms loop on the emulated bus")
                try:
                    r = loops[rate, busy] = bus_loop(leader_arm, rate, seconds, busy, arms=arms, wake_latency_us=wake,
                                                     slice_us=slice_req, sync_read=sync_read, fifo_priority=fifo)
                except (DriverError, RuntimeError) as err:  # EmulatorError, a busy process that did not start
                    raise fail(f"bench leader: {err}", code=1) from None
                table.add_row(f"{rate:g}", "yes" if busy else "no", f"{r['ticks_per_s']:.0f}",
                              f"{r['period_err_p50_ms']:.3f}", f"{r['period_err_p99_ms']:.3f}", str(r["overruns"]),
                              f"{floor['period_err_p99_ms']:.3f}",
                              f"{r['read_p50_ms']:.3f}", f"{r['read_p99_ms']:.3f}", f"{r['write_p50_ms']:.3f}",
                              f"{r['compute_p50_ms']:.3f}", f"{r['tick_p99_ms']:.3f}", str(r["late_wakes"]),
                              str(r["late_after_stretch"]), str(r["retries"]))
            progress("500 Hz: the arms loop with the factory's Return Delay Time (250: 500 us)")
            # read as the case it is set beside did (a plain read there: plain here too)
            same_read = "plain" if loops[500.0, False]["sync_read"] != "Fast Sync Read" else sync_read
            try:
                factory = bus_loop(leader_arm, 500.0, seconds, False, arms=arms, wake_latency_us=wake,
                                   slice_us=slice_req, sync_read=same_read, return_delay=None, fifo_priority=fifo)
            except (DriverError, RuntimeError) as err:  # EmulatorError, a busy process that did not start
                raise fail(f"bench leader: {err}", code=1) from None
            for name, haptics in computes:
                progress(f"compute only, {name}")
                compute.append(compute_tick(name, haptics=haptics))
            progress(f"host stalls, {stall_s:g} s")
            stalls = host_stalls(stall_s, wake)
            progress("hold: gravity compensation from 8 random poses, passive joints included")
            hold = hold_summary(leader_arm, poses=8, seconds=5.0)
        console.print(table)
        console.print("floor: the same pacer sleeping with no work, beside the same busy process or not; the loop "
                      "cannot be steadier than it on this machine", highlight=False)
        console.print("tick: the loop's own work (read, compute, write); late wakes: ticks that woke over a quarter "
                      "period late; after a stretched tick: those that followed a tick whose work took over half a "
                      "period and three times the median: the CPU was taken from the loop mid-tick (by the busy "
                      "process sharing its core, or by the host)", highlight=False)
        console.print(f"every case: {r['realtime']}; the servos read with {r['sync_read']}", highlight=False)
        for (name, haptics), c in zip(computes, compute):
            console.print(f"compute only ({name}, haptics {'on' if haptics else 'off'}): "
                          f"p50 {c['p50_us']:.1f} us, p99 {c['p99_us']:.1f} us per arm and tick", highlight=False)
        console.print("compute only runs ticks back to back; the loop's compute column is the same work right "
                      "after each tick's sleep (cold caches and a CPU waking up cost several times more on a VM)",
                      highlight=False)
        console.print(f"host stalls (a thread that never sleeps, same wake-up request, {stalls['seconds']:g} s): "
                      f"{stalls['gaps_over_0_5_ms']} gaps over 0.5 ms, {stalls['gaps_over_1_ms']} over 1 ms, longest "
                      f"{stalls['longest_ms']:.2f} ms; each one lands in some tick's period error", highlight=False)
        console.print(hold["line"], highlight=False)
        fast = r["sync_read"] == "Fast Sync Read"
        w = predicted_wire_ms(motors, fast=fast)
        console.print(f"real servos at 4 Mbit/s: {w['read_bytes'] + w['write_bytes']} bytes a tick = "
                      f"{w['wire_ms']:.3f} ms on the wire, {w['with_latency_ms']:.2f} ms with a 1 ms USB latency "
                      "timer (plus compute)", highlight=False)
        added = predicted_wire_ms(motors, fast=factory["sync_read"] == "Fast Sync Read", return_delay_us=500.0)
        console.print(return_delay_line(loops[500.0, False], factory, added["delay_ms"]), highlight=False)

    @bench_app.command("base")
    def base() -> None:
        """The base module: pose mapping and the phone link.

        The paper's mapping per phone pose, and the phone link
        (TLS websocket on loopback): rate and round trip."""
        from modpack.modules.base.bench import run as base_bench

        with BenchProgress("bench base", BASE_STEPS_S) as progress:
            r = base_bench(progress=progress)
        table = Table(title="modpack bench base", title_justify="left")
        for col in ("mapping us/pose", "link rate Hz", "link RTT p50 ms", "link RTT p99 ms"):
            table.add_column(col, justify="right")
        table.add_row(f"{r['mapping_us_per_pose']:.1f}", f"{r['link_rate_hz']:.1f}", f"{r['link_rtt_p50_ms']:.2f}",
                      f"{r['link_rtt_p99_ms']:.2f}")
        console.print(table)

    @bench_app.command("exit")
    def exit_cost(
        trials: int = typer.Option(5, min=1, max=100, help="Trials of each way to exit."),
        load: int = typer.Option(0, min=0, max=16, help="CPU-bound processes running beside it (a busy host)."),
    ) -> None:
        """What a worker's exit costs: the interpreter's own exit against exit_now.

        A worker that has imported torch, zenoh and MuJoCo, from its last print to the process
        gone. Every worker ends with exit_now (threads joined, exit handlers run, no module
        teardown): the supervisor's stop grace is 5 s, however busy the host."""
        from modpack.runtime.exit_bench import WAYS, run as exit_bench, summary

        with BenchProgress("bench exit", [2.5] * (trials * len(WAYS))) as progress:
            results = exit_bench(trials, load, progress=progress)
        table = Table(title=f"modpack bench exit ({load} CPU-bound processes beside, {trials} trials each)",
                      title_justify="left")
        for col in ("way", "median ms", "max ms"):
            table.add_column(col, justify="right" if col != "way" else "left")
        for way, times in results.items():
            median, worst = summary(times)
            table.add_row(way, f"{median:.0f}", f"{worst:.0f}")
        console.print(table)

    @bench_app.command("head")
    def head(
        seconds: float = typer.Option(10.0, min=1.0, max=600, help="Seconds of video to measure."),
        video_robot: str = typer.Option("rby1m", help="Robot whose head camera is streamed."),
    ) -> None:
        """The head module: neck IK and the head camera to a headset.

        arx5 neck IK solve time (tracking, unreachable, cold), and the head
        camera streamed to a fake headset over avp-stream's WebRTC path
        (rate, latency from capture to sent)."""
        from modpack.config import ConfigError, compose
        from modpack.modules.head.bench import bench_ik, bench_video
        from modpack.modules.head.video import VideoError, head_cameras

        with user_errors(ConfigError, VideoError, prefix=f"bench head: --video-robot {video_robot}: "):
            cfg = compose([f"robot={video_robot}", "modules=[head]"])
            if not head_cameras(cfg.robot, cfg.modules.head):
                raise VideoError("the robot has no camera on its head")
        with BenchProgress("bench head", [IK_S, seconds + VIDEO_START_S]) as progress:
            progress("the neck IK: tracking, unreachable and cold targets")
            ik = bench_ik()
            progress(f"streaming {video_robot}'s head camera to a fake headset for {seconds:g} s")
            video = bench_video(video_robot, seconds)
        if "error" in video:
            raise fail(f"bench head: {video['error']}", code=1)
        for title, figures in (("neck IK (arx5, pinocchio DLS)", ik), (f"head video ({video_robot}, WebRTC)", video)):
            table = Table(title=f"modpack bench head: {title}", title_justify="left")
            table.add_column("figure")
            table.add_column("value", justify="right")
            for key, value in figures.items():
                table.add_row(key, ", ".join(value) if isinstance(value, list) else str(value))
            console.print(table)

    @bench_app.command("sim")
    def sim(
        seconds: float = typer.Option(20.0, min=5.0, max=600, help="Seconds of each teleop-stack run (cameras on, then off)."),
        robot: str = typer.Option("arx5", help="Robot of the stack runs (arx5 runs cloth, rby1m runs box)."),
    ) -> None:
        """The MuJoCo simulation: physics ticks and steps per second, render milliseconds per
        frame of every camera, flex cloth against the proxy, and the teleop stack (bridge,
        camera renderer, scripted operator) with cameras on and off in one run: the bridge's
        rate and period-error p99, the renderer's frame rate and the real-time factor."""
        from modpack.sim.physics import bench as sim_bench

        task = dict(sim_bench.SCENES)[robot] if robot in dict(sim_bench.SCENES) else None
        if task is None:
            raise fail(f"bench sim: --robot must be one of {', '.join(dict(sim_bench.SCENES))}")
        runs = []
        with BenchProgress("bench sim", [*SIM_STEPS_S, seconds + SIM_STACK_START_S, seconds + SIM_STACK_START_S]) as progress:
            progress("physics rates, each robot in its task's scene")
            physics = sim_bench.physics_rates()
            progress("rendering every camera")
            renders = sim_bench.render_times()
            progress("cloth models")
            cloth = sim_bench.cloth_models()
            for cameras in (True, False):
                progress(f"teleop stack, {robot} {task}, cameras {'on' if cameras else 'off'}, {seconds:g} s")
                try:
                    runs.append(sim_bench.stack_run(robot, task, seconds, cameras))
                except RuntimeError as err:
                    raise fail(f"bench sim: {err}", code=1) from None
        table = Table(title="physics (MuJoCo follower, task scene)", title_justify="left")
        for col in ("scene", "nq", "bodies", "bridge ticks/s", "mj_step/s"):
            table.add_column(col, justify="left" if col == "scene" else "right")
        for r in physics:
            table.add_row(r["scene"], str(r["nq"]), str(r["nbody"]), f"{r['ticks_per_s']:.0f}", f"{r['steps_per_s']:.0f}")
        console.print(table)
        table = Table(title="render, ms per frame (EGL on the CPU, one thread)", title_justify="left")
        for col in ("robot", "camera", "size", "depth", "ms"):
            table.add_column(col, justify="left" if col in ("robot", "camera") else "right")
        for r in renders:
            table.add_row(r["robot"], r["camera"], r["size"], "yes" if r["depth"] else "-", f"{r['ms']:.1f}")
        console.print(table)
        table = Table(title="cloth: flex against the proxy", title_justify="left")
        table.add_column("model")
        table.add_column("steps/s", justify="right")
        for r in cloth:
            table.add_row(r["model"], f"{r['steps_per_s']:.0f}")
        console.print(table)
        table = Table(title=f"teleop stack ({robot} {task}, scripted operator, 320x240 cameras)", title_justify="left")
        for col in ("cameras", "bridge Hz", "bridge p50 ms", "bridge p99 ms", "renderer Hz", "real-time factor"):
            table.add_column(col, justify="left" if col == "cameras" else "right")
        for r in runs:
            b = r["bridge"]
            table.add_row("on" if r["cameras"] else "off", f"{b['rate_hz']:.0f}", f"{b['p50']:.3f}", f"{b['p99']:.3f}",
                          f"{r['renderer']['rate_hz']:.1f}" if "renderer" in r else "-",
                          f"{r['real_time_factor']:.3f}" if "real_time_factor" in r else "-")
        console.print(table)
        on, off = runs
        console.print(f"bridge period-error p99, cameras on / off: "
                      f"{sim_bench.ratio(on['bridge']['p99'], off['bridge']['p99']):.2f}x (target <= 1.2x)")

    @bench_app.command("record")
    def record(
        seconds: float = typer.Option(60.0, min=5.0, max=3600, help="Seconds of recording (one episode)."),
        keep: bool = typer.Option(False, "--keep", help="Keep the recorded dataset (its folder is printed)."),
        fifo_priority: int = typer.Option(
            FIFO_DEFAULT, min=-1, max=98,
            help="SCHED_FIFO priority of the arms loop, as realtime.cpu_fifo_priority; -1: the normal class."),
        pipelines: str = typer.Option(
            "zarrs,zarr", help="record.write_pipeline values to record with, one episode each, in this run "
                               "(zarrs: Rust, the default; zarr: zarr-python's own)."),
        camera_writers: int = typer.Option(1, min=1, max=16, help="record.camera_writers: writer processes the cameras are split over."),
    ) -> None:
        """The recorder: four 240x320 RGB cameras and a depth camera at 30 Hz, two 500 Hz joint
        streams and two 100 Hz wrench streams, beside the arms loop.

        Samples missed, the writers' capacity as a multiple of real time, CPU per writer and
        stream type, storage against raw, the arms loop's period-error p99 with the recorder
        off and on (same run), once for each write pipeline, and the image codecs compared on
        the same frames."""
        import shutil
        import tempfile
        from pathlib import Path

        from modpack.recording.bench import codec_table, record_load, rendered_frames, source_only, synthetic_frames
        from modpack.recording.write_pipeline import PIPELINES

        chosen = [p.strip() for p in pipelines.split(",") if p.strip()]
        if not chosen or any(p not in PIPELINES for p in chosen):
            raise fail(f"bench record: --pipelines {pipelines!r}: give one or more of {', '.join(PIPELINES)}, "
                       "comma-separated")
        fifo = _fifo_option(fifo_priority, "bench record")
        root = Path(tempfile.mkdtemp(prefix="modpack-bench-record-"))
        runs = {}
        try:
            steps = [seconds + RECORD_START_S] * (1 + len(chosen)) + list(CODECS_S)
            with BenchProgress("bench record", steps) as progress:
                progress(f"the arms loop beside the load generator, no recorder, for {seconds - 2:g} s")
                off = source_only(seconds, root / "off", fifo)
                for pipeline in chosen:
                    progress(f"recording the load for {seconds:g} s beside the arms loop ({pipeline} pipeline)")
                    runs[pipeline] = record_load(seconds, root / pipeline, fifo_priority=fifo, pipeline=pipeline,
                                                 camera_writers=camera_writers)
                progress("comparing the image codecs on synthetic frames")
                codecs = {"synthetic 240x320 frames, +-8 noise per channel": codec_table(synthetic_frames())}
                progress("comparing the image codecs on MuJoCo renders of the cloth task")
                codecs["MuJoCo renders of the cloth task, 240x320, 3 cameras x 8 views"] = codec_table(rendered_frames())
        except RuntimeError as err:
            raise fail(f"bench record: {err}", code=1) from None
        finally:
            if not keep:
                shutil.rmtree(root, ignore_errors=True)
        for pipeline, r in runs.items():
            _print_recording(r, off, pipeline)
        for source, rows in codecs.items():
            codec = Table(title=f"image codecs ({source})", title_justify="left")
            for col in ("codec", "quality", "size/raw", "encode ms", "decode ms", "PSNR dB"):
                codec.add_column(col, justify="left" if col == "codec" else "right")
            for c in rows:
                codec.add_row(c["codec"], str(c["quality"] or "-"), f"{c['ratio']:.3f}", f"{c['encode_ms']:.2f}",
                              f"{c['decode_ms']:.2f}", "lossless" if c["psnr_db"] == float("inf") else f"{c['psnr_db']:.1f}")
            console.print(codec)
        console.print("missed: sequence numbers the recorder never saw on the bus; writing s: wall time the writers "
                      "spent writing those streams; capacity: episode length / writing time", highlight=False)
        if keep:
            console.print(f"dataset kept in {root}")

    def _print_recording(r: dict, off: dict, pipeline: str) -> None:
        """One recording's tables: per stream type, per writer process, and the arms loop beside it."""
        duration = r["duration_s"]
        kinds = {"rgb": lambda n: n.startswith("camera/") and not n.endswith("/depth"),
                 "depth": lambda n: n.endswith("/depth"), "joints": lambda n: n.startswith("state/") and "wrench" not in n,
                 "wrench": lambda n: n.endswith("/wrench")}
        table = Table(title=f"modpack bench record ({duration:.1f} s episode, {pipeline} write pipeline)",
                      title_justify="left")
        for col in ("streams", "n", "rows", "missed", "rate Hz each", "raw MB", "on disk MB", "disk/raw", "writing s",
                    "capacity x real time"):
            table.add_column(col, justify="left" if col == "streams" else "right")
        for kind, match in kinds.items():
            rows = [v for n, v in r["streams"].items() if match(n)]
            if not rows:
                continue
            raw, disk = sum(v["raw_bytes"] for v in rows), sum(v["disk_bytes"] for v in rows)
            flush = sum(v["flush_s"] or 0.0 for v in rows)
            table.add_row(kind, str(len(rows)), str(sum(v["rows"] for v in rows)), str(sum(v["gaps"] for v in rows)),
                          f"{np.mean([v['rate_hz'] or 0 for v in rows]):.1f}", f"{raw / 1e6:.1f}", f"{disk / 1e6:.2f}",
                          f"{disk / raw:.3f}", f"{flush:.2f}", f"{duration / flush:.1f}" if flush else "-")
        console.print(table)
        writers = Table(title=f"writer processes ({pipeline} write pipeline)", title_justify="left")
        for col in ("process", "streams", "CPU %", "writing s", "capacity x real time"):
            writers.add_column(col, justify="left" if col in ("process", "streams") else "right")
        for name, (wall, cpu) in sorted(r["cpu"].items()):
            own = [n for n, v in r["streams"].items() if v["writer"] == name]
            flush = sum(r["streams"][n]["flush_s"] or 0.0 for n in own)
            writers.add_row(name, str(len(own)) if own else "-", f"{100 * cpu / wall:.0f}",
                            f"{flush:.2f}" if own else "-", f"{duration / flush:.1f}" if flush else "-")
        console.print(writers)
        on = r["arms_loop"]
        if "error" in on or "error" in off:
            console.print(f"[red]arms loop: {on.get('error') or off.get('error')}[/]")
            return
        console.print(f"arms loop (arx5_6dof x 2, 500 Hz, beside the load generator) period-error p99: "
                      f"{off['p99_ms']:.3f} ms without the recorder, {on['p99_ms']:.3f} ms with it ({pipeline}) = "
                      f"{on['p99_ms'] / off['p99_ms']:.2f}x ({off['ticks_per_s']:.0f} and "
                      f"{on['ticks_per_s']:.0f} ticks/s; {on['realtime']})", highlight=False)
        console.print(f"its floor (the same pacer with no work, beside it at the same time): p99 "
                      f"{off['floor_p99_ms']:.3f} ms without the recorder, {on['floor_p99_ms']:.3f} ms with it; "
                      f"late wakes {off['floor_late_wakes']} and {on['floor_late_wakes']}", highlight=False)
        console.print(f"arms loop late wakes (over a quarter period): {off['late_wakes']} without the recorder, "
                      f"{on['late_wakes']} with it; of them after a tick whose servo reads were stretched (the "
                      f"emulated servos share the CPU with the load): {off['late_after_stretch']} and "
                      f"{on['late_after_stretch']}", highlight=False)

    @bench_app.command("data")
    def data(
        overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides (robot, task, policy), e.g. task=box robot=rby1m"),
        dataset: Optional[Path] = typer.Option(None, "--dataset", help="A recorded dataset folder; default: a synthetic one of the robot's streams."),
        batches: int = typer.Option(20, min=2, max=10000, help="Batches timed per worker count."),
        episodes: int = typer.Option(4, min=1, max=1000, help="Synthetic episodes (without --dataset)."),
        seconds: float = typer.Option(10.0, min=3.0, max=600, help="Length of each synthetic episode."),
    ) -> None:
        """Training-data throughput: samples/s through the DataLoader (crop, augmentation, batches)
        and the frame cache's decoding rate, with 0, 1, 2 and all workers."""
        from modpack.config import ConfigError, compose

        if dataset is not None and not dataset.is_dir():
            raise fail(f"bench data: --dataset {dataset}: {'not a folder' if dataset.exists() else 'no such folder'}")
        with user_errors(ConfigError, prefix="bench data: "):
            cfg = compose(["task=cloth", *(overrides or [])])  # a bad override fails now, not after torch has loaded
        from modpack.datasets.reader import DatasetError
        from modpack.policy.bench import bench_data, worker_counts
        from modpack.policy.errors import PolicyError

        steps = (dataset is None) + 2 * len(worker_counts())  # bench_data's progress reports
        try:
            with user_errors(ConfigError, PolicyError, DatasetError, prefix="bench data: "), \
                    BenchProgress("bench data", steps) as progress:
                info, rows = bench_data(["task=cloth", *(overrides or [])], dataset, batches, episodes, seconds,
                                        progress=progress)
        except StopIteration:  # the loader's first epoch had no full batch
            raise fail(f"bench data: the dataset has fewer training samples than one batch (policy.batch_size="
                       f"{cfg.policy.batch_size}): more --episodes or --seconds, or a smaller policy.batch_size") from None
        table = Table(title=f"modpack bench data ({info['dataset']}: {info['episodes']} episodes, {info['samples']} samples; "
                            f"{len(info['images'])} images a step at {info['image_size']} px; batch {info['batch_size']})",
                      title_justify="left")
        for col in ("workers", "samples/s (crop, augment, collate)", "frames/s decoded (cache build)"):
            table.add_column(col, justify="right")
        for r in rows:
            table.add_row(str(r.workers), f"{r.samples_per_s:.0f}", f"{r.frames_per_s:.0f}")
        console.print(table)

    @bench_app.command("train")
    def train(
        overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides (robot, task, policy), e.g. task=box robot=rby1m"),
        steps: int = typer.Option(5, min=1, max=1000, help="Optimiser steps timed (default CPU model)."),
        chunks: int = typer.Option(50, min=5, max=10000, help="DDIM chunks timed (default CPU model)."),
        paper_chunks: int = typer.Option(10, min=3, max=1000, help="DDIM chunks timed (the paper's size)."),
    ) -> None:
        """Train step time and samples/s of the default CPU model, and the latency of one DDIM
        chunk (p50, p99) for it and for the paper's CLIP ViT-B/16 size, on this machine's CPU."""
        from modpack.config import ConfigError, compose

        with user_errors(ConfigError, prefix="bench train: "):
            compose(["task=cloth", *(overrides or [])])  # a bad override fails now, not after torch has loaded
        from modpack.datasets.reader import DatasetError
        from modpack.policy.bench import bench_train
        from modpack.policy.errors import PolicyError

        with user_errors(ConfigError, PolicyError, DatasetError, prefix="bench train: "), \
                BenchProgress("bench train", 3) as progress:  # bench_train's progress reports
            rows = bench_train(["task=cloth", *(overrides or [])], steps, chunks, paper_chunks, progress=progress)
        import torch

        table = Table(title=f"modpack bench train (CPU, {torch.get_num_threads()} threads)", title_justify="left")
        for col in ("model", "params M", "train step ms", "samples/s", "DDIM chunk p50 ms", "p99 ms"):
            table.add_column(col, justify="left" if col == "model" else "right")
        for r in rows:
            table.add_row(r.name, f"{r.params_m:.1f}", "-" if r.step_ms is None else f"{r.step_ms:.0f}",
                          "-" if r.samples_per_s is None else f"{r.samples_per_s:.1f}",
                          f"{r.chunk_p50_ms:.1f}", f"{r.chunk_p99_ms:.1f}")
        console.print(table)
        console.print("a chunk: the observation encoded once, then 16 DDIM steps of the DiT (policy.num_inference_steps); "
                      "deployment at 10 Hz with 8 actions a chunk needs a chunk in well under 0.8 s", highlight=False)

    @bench_app.command("deploy")
    def deploy(
        overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides for both runs, e.g. robot.bridge.backend=mujoco"),
        seconds: float = typer.Option(20.0, min=5.0, max=3600, help="Seconds of each rollout."),
        checkpoint: Optional[Path] = typer.Option(None, help="A checkpoint to run (default: the default CPU model, made first)."),
    ) -> None:
        """The command stream with a policy and with a policy that does no work (the floor), in one
        run: bridge and player period error, the longest command gap, chunks, inference time, holds.

        Both runs are the real deploy stack (bridge, policy process, chunk player, recorder) on
        the kinematic follower unless an override picks another; cameras 320x240 at 15 Hz."""
        from modpack.config import ConfigError, compose

        with user_errors(ConfigError, prefix="bench deploy: "):
            compose(["robot=arx5", "task=cloth", *(overrides or [])])  # a bad override fails before torch loads
        if checkpoint is not None and not checkpoint.expanduser().is_file() and not (checkpoint.expanduser() / "latest.pt").is_file():
            raise fail(f"bench deploy: no checkpoint at {checkpoint}")
        from modpack.deploy.bench import SMALL_CAMERAS, bench_deploy
        from modpack.deploy.commands import DeployError
        from modpack.policy.errors import PolicyError

        steps = ([] if checkpoint else [DEPLOY_MODEL_S]) + [seconds + DEPLOY_START_S] * 2
        with user_errors(ConfigError, PolicyError, DeployError, prefix="bench deploy: "), \
                BenchProgress("bench deploy", steps) as progress:
            runs = bench_deploy(seconds, [*SMALL_CAMERAS, *(overrides or [])],
                                checkpoint.expanduser() if checkpoint else None, free_tcp_port, progress)
        table = Table(title=f"modpack bench deploy ({seconds:g} s rollouts)", title_justify="left")
        for col in ("run", "bridge Hz", "bridge p50 ms", "bridge p99 ms", "player p99 ms", "command gap max ms",
                    "chunks", "inference p50 ms", "p99 ms", "holds"):
            table.add_column(col, justify="left" if col == "run" else "right")
        for r in runs:
            table.add_row(r.name, f"{r.bridge_hz:.0f}", f"{r.bridge_p50_ms:.3f}", f"{r.bridge_p99_ms:.3f}",
                          f"{r.player_p99_ms:.3f}", f"{r.command_gap_max_ms:.1f}", str(r.chunks),
                          "-" if r.inference_p50_ms is None else f"{r.inference_p50_ms:.0f}",
                          "-" if r.inference_p99_ms is None else f"{r.inference_p99_ms:.0f}", str(r.holds))
        console.print(table)
        floor, real = runs
        if floor.bridge_p99_ms > 0 and real.player_p99_ms > 0:
            console.print(f"with the policy / the floor: bridge p99 {real.bridge_p99_ms / floor.bridge_p99_ms:.2f}x, "
                          f"player p99 {real.player_p99_ms / floor.player_p99_ms:.2f}x; inference: observation to chunk "
                          f"in the policy process; a hold: a chunk ran out before the next came", highlight=False)
        for r in runs:
            for failure in r.failures:
                console.print(f"[red]{r.name}: {failure}[/]")

    app.add_typer(bench_app, name="bench")
