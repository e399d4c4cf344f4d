"""The arms module: two leader arms (one Dynamixel bus each) drive the follower's arms.

Each tick, per arm: one sync read of the leader's servos, the torque law (gravity
compensation, damping, two EMAs, gain, haptics; `control.py`), one sync write of goal
currents, the joint mapping to the follower (`mapping.py`), and `cmd/<arm>`. Before the
follower obeys, the leader must be close to it (`engage.py`), then the follower ramps over
`ramp_time`. With leader_arm.backend=sim the module starts the Protocol 2.0 emulator itself
and talks to it through the same driver; with operator=scripted the emulator's scripted hand
moves the leaders (with the expert operator, to the targets the expert sends). A servo alert or a lost bus stops the run with the reason; torque goes off
on every exit path (teardown closes every driver).
"""

from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import JointCommand, JointState, Wrench
from modpack.leader.driver import DriverError, LeaderDriver
from modpack.modules.arms import setup as arms_setup
from modpack.modules.arms.control import ArmController, HapticTerm, LeaderModel
from modpack.modules.arms.engage import Ramp, check_engage
from modpack.modules.arms.mapping import unwrap_offsets
from modpack.modules.module import Module
from modpack.runtime.process import FatalError


SIM_LATENCY_MS = 50.0  # ms, latency allowance of the emulated bus (see __init__)


class ArmsModule(Module):
    realtime = True  # 500 Hz on the servo bus: wake-up latency and slice requests (runtime/realtime.py)

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.acfg = cfg.modules.arms
        self.rate_hz = float(self.acfg.rate_hz)
        self.arms = arms_setup.leader_arms(cfg)
        self.drivers: dict[str, LeaderDriver] = {}
        self.emulator = None
        self.phase = "starting"
        self.ramp: Optional[Ramp] = None
        self.last_now: Optional[float] = None
        self.counts = {"ticks": 0, "late": 0, "rejected": 0}
        self.bus_time = 0.0

    @classmethod
    def drives(cls, cfg) -> list[str]:
        return arms_setup.leader_arms(cfg)

    @classmethod
    def outputs(cls, cfg) -> dict[str, type]:
        return {f"leader/{arm}": JointState for arm in arms_setup.leader_arms(cfg)}

    @classmethod
    def missing_devices(cls, cfg) -> list[str]:
        if cfg.leader_arm is None:
            return []
        backend = arms_setup.leader_backend(cfg)
        if backend == "dynamixel" and cfg.operator.kind == "scripted":
            return ["the scripted operator moves emulated leader arms: leader_arm.backend=dynamixel needs operator=hardware"]
        return [f"leader_arm.ports.{arm} is not set: the serial port of the {arm} leader "
                f"(e.g. leader_arm.ports.{arm}=/dev/ttyUSB0; leader_arm.backend=sim for the emulator)"
                for arm in arms_setup.missing_ports(cfg)]

    @classmethod
    def calibration_files(cls, cfg) -> list:
        # the file this run reads: the real arms' or the emulator's (arms_setup.calibration_file)
        return [arms_setup.calibration_file(cfg)] if cfg.leader_arm else []

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        cfg, a = self.cfg, self.acfg
        if not self.arms:
            raise FatalError("arms: no follower arm matches the leader arm's arms "
                             f"{list(cfg.leader_arm.arms) if cfg.leader_arm else []}")
        self.motors = arms_setup.load_leader(cfg)
        self.mappings, self.calibrations, self.calibration_note = arms_setup.arm_mappings(cfg, self.motors, self.arms)
        backend = arms_setup.leader_backend(cfg)
        if backend == "sim":
            from modpack.leader.emulator import EmulatorProcess

            from modpack.bus.follow import child_settings

            expert = child_settings(self.bus) if self.options.get("expert") else None
            self.emulator = EmulatorProcess(arms_setup.emulator_options(cfg, self.motors, self.arms, self.mappings, expert))
            ports = dict(self.emulator.ports)
            # the emulator is a process competing for the CPU with everything else on this machine
            # (at start-up, with every module importing at once, it can be starved for tens of ms):
            # allow it 50 ms where a real adapter gets latency_timer
            latency = max(float(a.latency_timer), SIM_LATENCY_MS)
        elif backend == "dynamixel":
            latency = float(a.latency_timer)
            ports = dict(cfg.leader_arm.ports)
            missing = arms_setup.missing_ports(cfg)  # plan_teleop said so before anything started
            if missing:
                raise FatalError(f"arms: leader_arm.ports.{missing[0]} is not set (e.g. leader_arm.ports.{missing[0]}=/dev/ttyUSB0)")
        else:
            raise FatalError(f"arms: leader_arm.backend must be sim or dynamixel, not {backend!r}")
        model = LeaderModel(self.motors.urdf)
        haptics = arms_setup.haptics_enabled(cfg)
        hcfg = cfg.modules.get("haptics") if "haptics" in cfg.modules else None
        self.wrench_timeout = float(hcfg.wrench_timeout) if hcfg is not None else 0.05
        deadband = float(hcfg.wrench_deadband) if hcfg is not None else 1.0
        self.controllers: dict[str, ArmController] = {}
        self.wrench_subs = {}
        for arm in self.arms:
            limits, gripper_ma = arms_setup.joint_limits(cfg, self.motors, arm)
            has_wrench = haptics and bool(cfg.robot.groups[arm].wrench_sensor)
            haptic = HapticTerm(self.motors.dof, cfg.gains.haptic_gain, cfg.gains.haptic_arm_scale.get(arm, 1.0),
                                cfg.gains.haptic_rate_limit, deadband) if has_wrench else None
            self.controllers[arm] = ArmController(LeaderModel(self.motors.urdf) if arm != self.arms[0] else model,
                                                  limits, alpha=cfg.gains.ema_alpha, gain=cfg.gains.gravity_scale,
                                                  gravity=bool(a.gravity_compensation), haptic=haptic)
            driver = LeaderDriver(arm, ports[arm], self.motors, cfg.leader_arm.baudrate,
                                  current_limits_ma=[limits.total_limit_ma[i] if j.actuated else None
                                                     for i, j in enumerate(self.motors.joints)],
                                  gripper_limit_ma=gripper_ma, watchdog_s=a.bus_watchdog, retries=a.comm_retries,
                                  latency_ms=latency, sync_read=a.sync_read)
            self.drivers[arm] = driver.open()
            if has_wrench:
                self.wrench_subs[arm] = self.bus.subscribe(keys.wrench_stream(arm), Wrench)
        self._first_reading()
        self.state_subs = {arm: self.bus.subscribe(keys.state_stream(arm), JointState) for arm in self.arms}
        self.cmd_pubs = {arm: self.bus.publisher(keys.command_stream(arm), JointCommand) for arm in self.arms}
        self.leader_pubs = {arm: self.bus.publisher(f"leader/{arm}", JointState) for arm in self.arms}
        self.phase = "waiting for the follower"

    def _first_reading(self) -> None:
        """Unwrap multi-turn offsets (power cycle) and take the trigger's rest as 'open'."""
        from modpack.modules.arms import calibration

        lo = [j.lower for j in self.motors.joints]
        hi = [j.upper for j in self.motors.joints]
        for arm, driver in self.drivers.items():
            if arm in self.calibrations:
                servos = [{"id": r.bus_id, "model": r.model_number} for r in self.motors.servos]
                try:
                    calibration.check_hardware(arm, self.calibrations[arm], driver.port_name, servos, self.calibrations)
                except calibration.CalibrationError as err:
                    raise FatalError(str(err)) from None
            reading = driver.read()
            m = self.mappings[arm]
            if None not in lo + hi:
                m = unwrap_offsets(m, reading.position, lo, hi)
            if self.motors.gripper is not None and m.gripper_open is None:
                m.gripper_open = float(reading.position[-1])
                m.gripper_closed = m.gripper_open + float(self.acfg.gripper_travel)
            self.mappings[arm] = m

    # ------------------------------------------------------------------ loop
    def step(self, now: float) -> None:
        dt = 1.0 / self.rate_hz if self.last_now is None else min(now - self.last_now, 0.1)
        self.last_now = now
        self.counts["ticks"] += 1
        follower_q = {}
        grip = {}
        started = time.perf_counter()
        for arm in self.arms:  # both requests out first: the arms' round trips overlap
            self.drivers[arm].request()
        readings = {arm: self.drivers[arm].read() for arm in self.arms}  # BusLost / ServoAlert end the run
        bus_time = time.perf_counter() - started
        late = set()  # arms whose reading is too old to command with: their followers hold (bridge stale timeout)
        for arm in self.arms:
            driver, m, ctl, reading = self.drivers[arm], self.mappings[arm], self.controllers[arm], readings[arm]
            q_l, qd_l = m.leader_q(reading.position), m.leader_qd(reading.velocity)
            # Force feedback only once the follower tracks this leader: before that (waiting,
            # ramping) the follower's contact force comes from its own ramp, not from the
            # leader, and pushing the leader with it moves the pose the ramp is heading for.
            wrench = self._wrench(arm, now) if self.phase == "tracking" else None
            current = ctl.step(q_l, qd_l, dt, wrench)
            actuated = ctl.limits.actuated
            driver.write_currents(m.servo_current(current)[actuated])
            trigger = float(reading.position[-1]) if self.motors.gripper is not None else None
            follower_q[arm] = m.follower_q(q_l)
            grip[arm] = m.gripper(trigger)
            self.leader_pubs[arm].put(JointState(position=q_l, velocity=qd_l, effort=ctl.current,
                                                 gripper=grip[arm]))
            if time.monotonic() - reading.stamp > self.acfg.leader_timeout or reading.bus_time > self.acfg.leader_timeout:
                late.add(arm)  # the other arm still gets its current, its leader state and its command
        self.bus_time = 0.9 * self.bus_time + 0.1 * bus_time
        if late:
            self.counts["late"] += 1
        if self.phase.startswith("waiting"):
            if late:
                return
            if any(self.state_subs[arm].latest is None for arm in self.arms):
                return
            start = {}
            for arm in self.arms:
                f = np.asarray(self.state_subs[arm].latest.position, float)
                joints = [f"joint {i + 1} ({j.name})" for i, j in enumerate(self.motors.joints)]
                check_engage(arm, joints, follower_q[arm], f, self.acfg.engage_threshold)
                start[arm] = f.copy()
            self.ramp = {arm: Ramp(start[arm], self.acfg.ramp_time, now) for arm in self.arms}
            self.phase = "ramping"
        for arm in self.arms:
            if arm in late:
                continue
            target = self.ramp[arm].command(follower_q[arm], now)
            if not (np.all(np.isfinite(target)) and np.all(np.isfinite(grip[arm]))):
                self.counts["rejected"] += 1
                continue
            self.cmd_pubs[arm].put(JointCommand(position=target, gripper=grip[arm]))
        if self.phase == "ramping" and all(r.done(now) for r in self.ramp.values()):
            self.phase = "tracking"
            if self.emulator is not None and self.emulator.options.hand_waits:
                self.emulator.start_hand()  # the scripted operator moves once the robot is engaged

    def _wrench(self, arm: str, now: float) -> Optional[np.ndarray]:
        sub = self.wrench_subs.get(arm)
        if sub is None or sub.latest is None:
            return None
        age = sub.age(now)
        if age is None or age > self.wrench_timeout:
            return None  # stale wrench: no feedback rather than an old push
        w = sub.latest
        return np.concatenate([np.asarray(w.force, float), np.asarray(w.torque, float)])

    def stall_is_fault(self) -> bool:
        # real servos: a stalled loop is a fault; the emulator is a process of this machine,
        # and a read that waits on it while the loaded host holds it back is the host's
        return arms_setup.leader_backend(self.cfg) == "dynamixel"

    def status(self) -> str:
        if self.phase == "ramping" and self.ramp:
            frac = min(r.fraction(self.last_now or 0.0) for r in self.ramp.values())
            head = f"ramping {frac * 100:.0f}%"
        else:
            head = self.phase
        extra = f", bus {self.bus_time * 1e3:.2f} ms/tick" if self.bus_time else ""
        if self.drivers and not all(d.fast for d in self.drivers.values()):
            extra += ", plain sync read"  # slower than Fast Sync Read; the driver's read_note says why
        for driver in self.drivers.values():
            if driver.adapter_note:
                extra += f", {driver.adapter_note}"  # the USB latency timer open() lowered
        late = f", late {self.counts['late']}" if self.counts["late"] else ""
        haptic = ", haptics on" if any(c.haptic is not None for c in getattr(self, "controllers", {}).values()) else ""
        note = getattr(self, "calibration_note", "")
        uncalibrated = f", {note}" if note.startswith("uncalibrated") else ""
        return f"{head}{extra}{late}{haptic}{uncalibrated}"

    def teardown(self) -> None:
        errors = []
        for arm, driver in self.drivers.items():
            try:
                driver.close()
            except Exception as err:  # keep going: every arm's torque must go off
                errors.append(f"{arm}: {err}")
        if self.emulator is not None:
            self.emulator.stop()
        if errors:
            raise DriverError("torque off failed on " + "; ".join(errors))


MODULE = ArmsModule
