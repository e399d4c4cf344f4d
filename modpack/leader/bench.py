"""Measurements of the leader arms (figures for the README; `modpack bench leader`).

- `hold_drift`: physics check of gravity compensation: the emulated arm (leader.urdf forward
  dynamics, friction, the servos' control tables) under the controller, no operator force,
  from random start poses; drift per joint after `seconds`, with compensation on or off.
- `hold_summary`: the same over every sampled pose (none skipped): actuated drift, and how far
  the passive joints sag (the figure the bench reports).
- `compute_tick`: the arms loop without the bus (gravity, haptics, mapping, clip).
- `bus_loop`: the full loop on the emulated bus (sync read, compute, sync write, publish to a
  local sink), paced at `rate_hz` with `RatePacer`, optionally beside a busy process.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from modpack.config.schema import RealtimeConfig
from modpack.leader import dxl
from modpack.leader.dxl import LeaderMotors, load_motors
from modpack.leader.emulator.bus import EmulatedArm
from modpack.leader.emulator.physics import DEFAULT_FRICTION, SERVO_FRICTION
from modpack.paths import leader_arms_dir

DEFAULT_FIFO = RealtimeConfig().cpu_fifo_priority  # what the arms module asks for by default


def _controller(motors: LeaderMotors, gravity: bool = True, haptics: bool = False, damping: float = 0.1):
    from modpack.modules.arms.control import ArmController, HapticTerm, JointLimits, LeaderModel

    limits = JointLimits.build([j.actuated for j in motors.joints], [j.torque_per_current for j in motors.joints],
                               [j.current_limit_ma for j in motors.joints],
                               [100.0 if j.actuated else None for j in motors.joints] if haptics else [],
                               [damping if j.actuated else None for j in motors.joints])
    haptic = HapticTerm(motors.dof, 1.0, 1.0, 50.0) if haptics else None
    return ArmController(LeaderModel(motors.urdf), limits, gravity=gravity, haptic=haptic)


def passive_held(motors: LeaderMotors, q: np.ndarray, model) -> bool:
    """True when every passive joint's own gravity torque is below its static friction (a pose
    no controller is needed for on those joints)."""
    g = model.gravity(q)
    for i, j in enumerate(motors.joints):
        if not j.actuated and abs(g[i]) >= 0.8 * SERVO_FRICTION.get(j.servo, DEFAULT_FRICTION)[0]:
            return False
    return True


@dataclass
class HoldResult:
    start: np.ndarray  # rad
    drift_deg: np.ndarray  # per joint, |q(T) - q(0)|


def hold_drift(leader: str = "arx5_6dof", poses: int = 5, seconds: float = 5.0, gravity: bool = True,
               seed: int = 0, rate_hz: float = 500.0, passive_static: bool = True) -> list[HoldResult]:
    """Drift of the emulated arm held by the controller (simulated time, the real control
    tables and physics; no pty). `passive_static` draws only poses whose passive joints
    friction holds by itself."""
    motors = load_motors(leader_arms_dir() / leader)
    ctl0 = _controller(motors)
    lo = np.array([j.lower for j in motors.joints])
    hi = np.array([j.upper for j in motors.joints])
    rng = np.random.default_rng(seed)
    out = []
    dt = 1.0 / rate_hz
    while len(out) < poses:
        q0 = rng.uniform(lo + 0.05, hi - 0.05)
        if passive_static and not passive_held(motors, q0, ctl0.model):
            continue
        arm = EmulatedArm(motors, q0=q0, start_time=0.0)
        ctl = _controller(motors, gravity=gravity)
        for row in motors.joints:
            if row.actuated:  # as the driver: the joint's Operating Mode (0, current), then torque on
                arm.servos[row.bus_id].write(dxl.OPERATING_MODE[0], bytes([row.operating_mode]))
                arm.servos[row.bus_id].write(dxl.TORQUE_ENABLE[0], b"\x01")
        t = 0.0
        for _ in range(int(round(seconds * rate_hz))):
            t += dt
            arm.advance(t)
            current = ctl.step(arm.body.q, arm.body.v, dt)
            for i, row in enumerate(motors.joints):
                if row.actuated:
                    reg = int(round(current[i] / row.current_unit_ma))
                    arm.servos[row.bus_id].write(dxl.GOAL_CURRENT[0], (reg & 0xFFFF).to_bytes(2, "little"))
        out.append(HoldResult(start=q0, drift_deg=np.degrees(np.abs(arm.body.q - q0))))
    return out


def hold_summary(leader: str = "arx5_6dof", poses: int = 8, seconds: float = 5.0, seed: int = 0,
                 rate_hz: float = 500.0) -> dict:
    """The hold over every sampled pose (uniform within the joint limits, none skipped): how far
    the actuated joints drift under gravity compensation, how far the passive joints (no
    torque, only friction) sag, and in how many poses friction alone holds the passive joints.
    `line` is the figure as the bench prints it."""
    motors = load_motors(leader_arms_dir() / leader)
    results = hold_drift(leader, poses=poses, seconds=seconds, seed=seed, rate_hz=rate_hz, passive_static=False)
    drift = np.array([r.drift_deg for r in results])  # poses x joints
    act = np.array([j.actuated for j in motors.joints])
    model = _controller(motors).model
    holds = np.array([passive_held(motors, r.start, model) for r in results])
    held = int(holds.sum())
    act_max = float(drift[:, act].max()) if act.any() else 0.0
    act_held = float(drift[holds][:, act].max()) if act.any() and held else 0.0
    out = {"leader": leader, "poses": len(results), "seconds": seconds,
           "actuated_drift_max_deg": act_max, "actuated_drift_held_max_deg": act_held,
           "actuated_drift_per_joint_deg": {motors.joints[i].name: float(drift[:, i].max()) for i in np.flatnonzero(act)},
           "passive_sag_per_joint_deg": {motors.joints[i].name: float(drift[:, i].max()) for i in np.flatnonzero(~act)},
           "passive_held_poses": int(held)}
    line = (f"hold ({leader}, {len(results)} random poses, {seconds:g} s each): actuated joints drift max "
            f"{act_max:.2f} deg")
    if (~act).any():
        k = int(np.flatnonzero(~act)[np.argmax(drift[:, ~act].max(axis=0))])
        out["passive_sag_max_deg"] = float(drift[:, k].max())
        out["passive_sag_joint"] = motors.joints[k].name
        line += (f"; passive joints sag up to {drift[:, k].max():.1f} deg ({motors.joints[k].name}); friction alone "
                 f"holds them in {held} of {len(results)} poses (there the actuated drift is at most "
                 f"{act_held:.2f} deg)")
    out["line"] = line
    return out


def compute_tick(leader: str = "rby1m_7dof", ticks: int = 20000, haptics: bool = True) -> dict:
    """Compute-only tick (us): mapping, gravity + damping + EMAs + haptic J^T F + clip, per arm."""
    from modpack.modules.arms.mapping import ArmMapping

    motors = load_motors(leader_arms_dir() / leader)
    ctl = _controller(motors, haptics=haptics)
    n = motors.dof
    mapping = ArmMapping(direction=np.ones(n), zero_offset=np.zeros(n), follower_sign=np.ones(n),
                         follower_offset=np.zeros(n), gripper_open=0.0, gripper_closed=0.6)
    rng = np.random.default_rng(0)
    lo = np.array([j.lower for j in motors.joints])
    hi = np.array([j.upper for j in motors.joints])
    qs = rng.uniform(lo, hi, (256, n))
    wrench = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])
    times = np.empty(ticks)
    for k in range(ticks):
        servo = qs[k % 256]
        t0 = time.perf_counter()
        q = mapping.leader_q(servo)
        current = ctl.step(q, np.zeros(n), 0.002, wrench if haptics else None)
        mapping.servo_current(current)
        mapping.follower_q(q)
        mapping.gripper(0.1)
        times[k] = time.perf_counter() - t0
    us = times * 1e6
    return {"leader": leader, "haptics": haptics, "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99)), "mean_us": float(us.mean())}


def _busy(stop, started) -> None:
    started.set()
    x = 0
    while not stop.is_set():
        x = (x * 31 + 7) % 1000003


@contextmanager
def _busy_beside(busy: bool):
    """A process that spins on a core for as long as the block runs (nothing when busy=False)."""
    ctx = mp.get_context("spawn")
    stop, started = ctx.Event(), ctx.Event()
    hog = ctx.Process(target=_busy, args=(stop, started), daemon=True) if busy else None
    if hog:
        hog.start()
        # spinning before the measurement starts: a spawned process takes seconds to start on a
        # loaded host, and one still starting when the case ended measured nothing beside it
        # (and then found its Event's semaphore gone: a traceback)
        if not started.wait(120):
            hog.kill()
            raise RuntimeError("the busy process did not start within 120 s")
    try:
        yield
    finally:
        if hog:
            stop.set()
            hog.join(30)
            if hog.is_alive():
                hog.kill()


def pacer_floor(rate_hz: float = 500.0, seconds: float = 5.0, busy: bool = False,
                wake_latency_us: Optional[int] = 0, slice_us: Optional[int] = 100,
                fifo_priority: Optional[int] = DEFAULT_FIFO) -> dict:
    """The same RatePacer with no work at all, beside the same busy process and under the same
    realtime requests: the period error this machine alone gives a sleeping loop, the floor
    under the loop's figure."""
    from modpack.runtime.pacing import RatePacer
    from modpack.runtime.realtime import Realtime

    with _busy_beside(busy), Realtime(wake_latency_us, slice_us, fifo_priority):
        pacer = RatePacer(rate_hz, window=int(rate_hz * seconds) + 10)
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            pacer.wait()
    return {"rate_hz": rate_hz, "busy": busy, "ticks_per_s": pacer.measured_rate(),
            "period_err_p50_ms": pacer.period_error_ms(50), "period_err_p99_ms": pacer.period_error_ms(99),
            "overruns": pacer.overruns, "late_wakes": int((pacer.lateness_ms() > 0.25e3 / rate_hz).sum())}


def bus_loop(leader: str = "arx5_6dof", rate_hz: float = 500.0, seconds: float = 5.0, busy: bool = False,
             arms: int = 2, wake_latency_us: Optional[int] = 0, slice_us: Optional[int] = 100,
             sync_read: str = "auto", return_delay: Optional[int] = 0, fifo_priority: Optional[int] = DEFAULT_FIFO) -> dict:
    """The full loop on the emulated bus, paced by RatePacer (sleep, as every process): `arms`
    arms (each on its own pseudo-terminal), read, computed and written per tick; the times
    returned are per tick (all arms). `wake_latency_us`, `slice_us` and `fifo_priority` are the
    requests the arms module makes (the `realtime` config; None: none), "realtime" says what was
    granted;
    `sync_read` is modules.arms.sync_read, "sync_read" how the driver reads; `return_delay` the
    Return Delay Time (2 us steps) the driver sets (0, as the arms module; None: the servos'
    own, the factory's 250), which the emulator waits before each status packet."""
    from modpack.bus.messages import JointCommand, JointState
    from modpack.bus import codec
    from modpack.leader.driver import LeaderDriver
    from modpack.leader.emulator import EmulatorOptions, EmulatorProcess
    from modpack.runtime.pacing import RatePacer
    from modpack.runtime.realtime import Realtime

    folder = leader_arms_dir() / leader
    motors = load_motors(folder)
    names = ["left_arm", "right_arm"][:arms]
    mid = [0.5 * (j.lower + j.upper) for j in motors.joints]
    with _busy_beside(busy), Realtime(wake_latency_us, slice_us, fifo_priority) as realtime:
        with EmulatorProcess(EmulatorOptions(leader=str(folder), arms=names, q0={a: mid for a in names},
                                             slice_us=slice_us, fifo_priority=fifo_priority)) as emu:
            drivers = [LeaderDriver(a, emu.ports[a], motors, 4_000_000,
                                    [j.current_limit_ma if j.actuated else None for j in motors.joints],
                                    latency_ms=16.0, retries=10, sync_read=sync_read, return_delay=return_delay).open()
                       for a in names]
            read_note = drivers[0].read_note
            ctls = [_controller(motors, haptics=True) for _ in names]
            realtime_note = realtime.describe()
            try:
                pacer = RatePacer(rate_hz, window=int(rate_hz * seconds) + 10)
                bus_t, comp_t, write_t = [], [], []
                t_end = time.monotonic() + seconds
                wrench = np.zeros(6)
                while time.monotonic() < t_end:
                    overruns = pacer.overruns
                    pacer.wait()
                    realtime.tick(pacer.overruns > overruns)
                    t0 = time.perf_counter()
                    for drv in drivers:  # as the arms module: every request out, then the replies
                        drv.request()
                    readings = [drv.read() for drv in drivers]
                    t1 = time.perf_counter()
                    for drv, ctl, r in zip(drivers, ctls, readings):
                        q = r.position[:motors.dof]
                        current = ctl.step(q, r.velocity[:motors.dof], 1.0 / rate_hz, wrench)
                        codec.encode_parts(JointCommand(position=q, gripper=np.zeros(1)))
                        codec.encode_parts(JointState(position=q, velocity=q, effort=current, gripper=np.zeros(1)))
                    t2 = time.perf_counter()
                    for drv, ctl in zip(drivers, ctls):
                        drv.write_currents(ctl.current[ctl.limits.actuated])
                    t3 = time.perf_counter()
                    bus_t.append(t1 - t0)
                    comp_t.append(t2 - t1)
                    write_t.append(t3 - t2)
            finally:
                for d in drivers:
                    d.close()
    ms = lambda xs, q: float(np.percentile(np.asarray(xs) * 1e3, q))  # noqa: E731
    tick_ms = (np.asarray(bus_t) + np.asarray(comp_t) + np.asarray(write_t)) * 1e3
    return {"leader": leader, "rate_hz": rate_hz, "busy": busy, "arms": arms,
            **late_after_stretch(pacer.lateness_ms(), tick_ms, 1e3 / rate_hz),
            "ticks_per_s": pacer.measured_rate(), "period_err_p50_ms": pacer.period_error_ms(50),
            "period_err_p99_ms": pacer.period_error_ms(99), "overruns": pacer.overruns,
            "read_p50_ms": ms(bus_t, 50), "read_p99_ms": ms(bus_t, 99),
            "write_p50_ms": ms(write_t, 50), "compute_p50_ms": ms(comp_t, 50), "compute_p99_ms": ms(comp_t, 99),
            "servos": len(motors.servos), "actuated": len(motors.actuated), "retries": sum(d.stats.retries for d in drivers),
            "realtime": realtime_note, "sync_read": read_note, "return_delay": return_delay}


def late_after_stretch(late_ms: np.ndarray, tick_ms: np.ndarray, period_ms: float) -> dict:
    """Where the late wake-ups come from. `late_ms[k]` is how late tick k woke (one per tick,
    from the pacer), `tick_ms[k]` how long its work took (read, compute, write). A tick is
    stretched when its work took over half a period and over three times the median: the CPU
    was taken from the loop mid-tick. A late wake (over a quarter period) right after a
    stretched tick was caused by it; the others came while the loop slept."""
    n = min(len(late_ms) - 1, len(tick_ms))
    if n < 1:
        return {"tick_p50_ms": 0.0, "tick_p99_ms": 0.0, "stretched_ticks": 0, "late_wakes": 0,
                "late_after_stretch": 0}
    wake = np.asarray(late_ms)[1:n + 1]  # the wake that follows tick k's work
    work = np.asarray(tick_ms)[:n]
    median = float(np.median(work))
    stretched = work > max(0.5 * period_ms, 3.0 * median)
    late = wake > 0.25 * period_ms
    return {"tick_p50_ms": median, "tick_p99_ms": float(np.percentile(work, 99)),
            "stretched_ticks": int(stretched.sum()), "late_wakes": int(late.sum()),
            "late_after_stretch": int((late & stretched).sum())}


def host_stalls(seconds: float = 3.0, wake_latency_us: Optional[int] = 0) -> dict:
    """How often this machine takes the CPU away from a thread that never sleeps, under the
    same wake-up latency request as the cases: a spin loop reads the clock back to back and
    counts the gaps. On bare metal they are tens of us; on a shared VM the host deschedules a
    vCPU for milliseconds at a time (more often when the request keeps idle vCPUs polling),
    which no setting inside the machine prevents, and which every sleeping loop inherits."""
    from modpack.runtime.realtime import WakeLatency

    gaps_05 = gaps_1 = 0
    longest = 0.0
    clock = time.perf_counter
    with WakeLatency(wake_latency_us):
        t_end = clock() + seconds
        last = clock()
        while last < t_end:
            now = clock()
            gap = now - last
            if gap > longest:
                longest = gap
            if gap > 0.0005:
                gaps_05 += 1
                if gap > 0.001:
                    gaps_1 += 1
            last = now
    return {"seconds": seconds, "gaps_over_0_5_ms": gaps_05, "gaps_over_1_ms": gaps_1, "longest_ms": longest * 1e3}


def predicted_wire_ms(servos, baudrate: int = 4_000_000, actuated: Optional[int] = None, latency_ms: float = 1.0,
                      fast: bool = True, return_delay_us: float = 0.0) -> dict:
    """Bytes on the wire per tick and what they cost on real servos: the read instruction (14 +
    n ids out) and its answer (Fast Sync Read: one packet of 8 + n x 14 bytes; plain Sync Read:
    n packets of 21), the sync write (14 + 3 x actuated out: Goal Current of the actuated joints
    only; the gripper's goal position is written once, at start), 10 bits a byte, one USB
    latency round trip for the read (the write needs no answer), and each servo's Return Delay
    Time before it answers (`return_delay_us`: 0 as the driver sets it, 500 the factory's; once
    for a Fast Sync Read, whose one packet the first servo opens, as the emulator waits it;
    n times for the plain one) in "delay_ms".

    `servos` is the arm (its LeaderMotors: both counts come from its motors.yaml) or the number
    of servos read, and then `actuated` must be given (len(motors.actuated)): it differs per arm
    (4 on arx5_6dof, 5 on rby1m_7dof)."""
    if isinstance(servos, LeaderMotors):
        if actuated is None:
            actuated = len(servos.actuated)
        servos = len(servos.servos)
    elif actuated is None:
        raise TypeError("predicted_wire_ms: give the arm (LeaderMotors) or actuated= (its actuated joint count)")
    answer = 8 + servos * (4 + 10) if fast else servos * (11 + 10)
    read_bytes = (14 + servos) + answer
    write_bytes = 14 + actuated * 3
    byte_ms = 10.0 / baudrate * 1e3
    delay_ms = return_delay_us * 1e-3 * (1 if fast else servos)
    wire_ms = (read_bytes + write_bytes) * byte_ms
    return {"read_bytes": read_bytes, "write_bytes": write_bytes, "wire_ms": wire_ms, "delay_ms": delay_ms,
            "with_latency_ms": wire_ms + latency_ms + delay_ms}


def main() -> None:  # python -m modpack.leader.bench
    for leader in ("arx5_6dof", "rby1m_7dof"):
        print(hold_summary(leader, poses=8)["line"])
        off = hold_drift(leader, poses=4, gravity=False, passive_static=False)
        print(leader, "comp off", np.max([r.drift_deg for r in off], 0).round(1))
    print(compute_tick())
    print(bus_loop(rate_hz=500, busy=True))


if __name__ == "__main__":
    main()
