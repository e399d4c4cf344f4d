"""What each servo drives in its Operating Mode: the current (mA) behind the joint torque.

- 0 current control: Goal Current, limited by Current Limit (the servo's `goal_current_ma()`).
- 3 position, 4 extended position: the position PID's output is a PWM (duty, 885 = 100 %),
  limited by PWM Limit; the motor then draws stall current x duty less its back-EMF
  (stall current x speed / no-load speed), limited by Current Limit.
- 5 current-based position: the position PID's output is a current, limited by Goal Current
  (by Current Limit where Goal Current is 0) and by Current Limit.
- 16 PWM: Goal PWM limited by PWM Limit, through the same motor model as modes 3 and 4.

The PID follows the X-series e-manual's controller: with the position error e in pulses,
KpP = P Gain(84)/128, KiP = I Gain(82)/65536 (per pulse and 1 ms firmware tick),
KdP = D Gain(80)/16 (per pulse per tick). The gains are read from the control table, which
holds the factory's values from power-up (servo.FACTORY_BY_MODEL) until a client writes others. The velocity terms (D, back-EMF) are handed to the physics as
joint damping so that the light wrist stays stable at the emulator's step; when a limit
clips the output, the whole current is applied as it is (no damping part).

Simplifications: no profile (Profile Velocity/Acceleration 0: the goal is a step), no
feedforward gains, and mode 3 does not clip the goal to Min/Max Position Limit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from modpack.leader import dxl
from modpack.leader.emulator.servo import GOAL_PWM, POSITION_D_GAIN, POSITION_I_GAIN, POSITION_P_GAIN, PWM_LIMIT

if TYPE_CHECKING:  # pragma: no cover
    from modpack.leader.emulator.bus import EmulatedArm
    from modpack.leader.emulator.servo import EmulatedServo

CURRENT, POSITION, EXTENDED_POSITION, CURRENT_POSITION, PWM = 0, 3, 4, 5, 16
PWM_DRIVEN = (POSITION, EXTENDED_POSITION, PWM)
POSITION_MODES = (POSITION, EXTENDED_POSITION, CURRENT_POSITION)
DRIVEN = POSITION_MODES + (PWM,)  # the modes this module drives (the others: Goal Current as it is)

PWM_FULL = 885  # PWM register value of 100 % duty
FIRMWARE_TICK = 0.001  # s, the servo's control period the I and D gains are scaled to

#: No-load speed (rev/min at the rated voltage), the e-manual's specification tables.
NO_LOAD_RPM = {
    "XL330-M288-T": 103.0,
    "XC330-T288-T": 114.0,
    "XL430-W250-T": 57.0,
    "XM430-W210-T": 77.0,
    "XM430-W350-T": 46.0,
    "XM540-W270-T": 39.0,
}
DEFAULT_NO_LOAD_RPM = 60.0


class ServoModes:
    """The joint servos' drives of one emulated arm, stepped with its physics."""

    def __init__(self, arm: "EmulatedArm"):
        self.arm = arm
        n = len(arm.joint_servos)
        self.integral = np.zeros(n)  # pulse x ticks, the I term's sum
        self.mode = [-1] * n  # the mode the integral belongs to
        self.current_ma = np.zeros(n)  # what each servo drives now (the physics' torque behind it)
        self.stall_ma = np.zeros(n)
        self.noload = np.zeros(n)  # rad/s
        for i, servo in enumerate(arm.joint_servos):
            stall = servo.servo.stall_at(servo.servo.rated_voltage)
            self.stall_ma[i] = stall.current * 1000.0
            self.noload[i] = NO_LOAD_RPM.get(servo.servo.name, DEFAULT_NO_LOAD_RPM) * 2 * math.pi / 60.0

    def drive(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint torques (N m) and motor damping (N m s/rad) for the next physics step."""
        arm = self.arm
        q, v = arm.body.q, arm.body.v
        tau = np.zeros(len(q))
        damping = np.zeros(len(q))
        for i, servo in enumerate(arm.joint_servos):
            table = servo.table
            mode = table[dxl.OPERATING_MODE[0]]
            if mode == CURRENT or table[dxl.TORQUE_ENABLE[0]] != 1 or servo.watchdog_tripped or mode not in DRIVEN:
                self.integral[i] = 0.0
                self.mode[i] = mode
                self.current_ma[i] = servo.goal_current_ma()
                tau[i] = arm._torque_per_ma[i] * self.current_ma[i]
                continue
            if mode != self.mode[i]:
                self.integral[i] = 0.0
                self.mode[i] = mode
            direction = arm.mounting.direction[i]
            speed = direction * v[i]  # rad/s in the servo's frame
            # mA of drive from the PID (or Goal PWM), and mA per rad/s of servo speed it loses
            pid_ma, per_speed = self._pid(i, servo, mode, arm.servo_angle(i, q[i]), speed, dt)
            limit = servo.current_limit_ma() if servo.has_current else math.inf
            total = pid_ma - per_speed * speed
            clipped = abs(total) > limit
            if clipped:
                total = math.copysign(limit, total)
            self.current_ma[i] = total
            kt = arm._torque_per_ma[i]  # N m per mA, signed by the mounting
            if clipped:  # Current Limit holds it: the whole current as it is
                tau[i] = kt * total
            else:  # the speed terms go to the physics as damping: -kt * per_speed * d v
                tau[i] = kt * pid_ma
                damping[i] = abs(kt) * per_speed
        return tau, damping

    def publish_current(self) -> None:
        """Present Current of the servos in a position or PWM mode: what they drive, not Goal Current."""
        arm = self.arm
        for i, servo in enumerate(arm.joint_servos):
            if self.mode[i] in DRIVEN and servo.torque_on:
                servo.set_present(arm.servo_angle(i, float(arm.body.q[i])),
                                  arm.mounting.direction[i] * float(arm.body.v[i]), float(self.current_ma[i]))

    def _pid(self, i: int, servo: "EmulatedServo", mode: int, angle: float, speed: float,
             dt: float) -> tuple[float, float]:
        """(mA of drive, mA lost per rad/s of servo speed: the D term unless the output is
        saturated, and the back-EMF of a PWM-driven servo)."""
        stall = self.stall_ma[i]
        emf = stall / self.noload[i] if mode in PWM_DRIVEN else 0.0  # back-EMF: no current at no-load speed
        if mode == PWM:
            pwm_limit = servo._get(PWM_LIMIT)
            goal = servo._get(GOAL_PWM, signed=True)
            pwm = max(-pwm_limit, min(pwm_limit, goal))
            return stall * pwm / PWM_FULL, emf
        kp = servo._get(POSITION_P_GAIN) / 128.0
        ki = servo._get(POSITION_I_GAIN) / 65536.0
        kd = servo._get(POSITION_D_GAIN) / 16.0
        error = (servo.goal_position_rad() - angle) / dxl.POSITION_UNIT  # pulses
        d_per_speed = kd * FIRMWARE_TICK / dxl.POSITION_UNIT  # output per rad/s (error falls as the servo turns)
        if mode == CURRENT_POSITION:
            unit = servo.servo.current_unit_ma if servo.has_current else 1.0
            limit = servo._get(dxl.CURRENT_LIMIT)
            goal = abs(servo._get(dxl.GOAL_CURRENT, signed=True))
            out_limit = min(goal, limit) if goal else limit
            scale = unit  # output in Goal Current units -> mA
        else:
            out_limit = servo._get(PWM_LIMIT)
            scale = stall / PWM_FULL  # output in PWM units -> mA of drive at stall
        out = kp * error + ki * (self.integral[i] + error * dt / FIRMWARE_TICK)
        clipped = abs(out - d_per_speed * speed) > out_limit
        if clipped:
            out = max(-out_limit, min(out_limit, out - d_per_speed * speed))
            return scale * out, emf  # saturated: the integral holds (anti-windup)
        self.integral[i] += error * dt / FIRMWARE_TICK
        return scale * out, scale * d_per_speed + emf

