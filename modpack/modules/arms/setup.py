"""Everything the arms module derives from the config before it talks to a bus: the leader's
motors, current limits from the gains preset, per-arm mappings (calibration or defaults),
and the emulator options for leader.backend=sim. Pure functions of the config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from modpack.leader.dxl import LeaderMotors, load_motors
from modpack.modules.arms import calibration
from modpack.modules.arms.control import JointLimits
from modpack.modules.arms.mapping import ArmMapping, mirror_signs
from modpack.paths import resolve_asset
from modpack.runtime.process import FatalError


class ArmsConfigError(FatalError):
    """The arms module cannot start from this config (one line)."""


def leader_arms(cfg) -> list[str]:
    """The follower groups driven by a leader arm."""
    la = cfg.get("leader_arm")
    if la is None:
        return []
    return [a for a in la.arms if a in cfg.robot.groups]


def haptics_enabled(cfg) -> bool:
    mods = cfg.modules
    return bool(mods.arms.haptics) or ("haptics" in mods and mods.get("haptics") is not None)


def load_leader(cfg) -> LeaderMotors:
    la = cfg.get("leader_arm")
    if la is None:
        raise ArmsConfigError(f"robot {cfg.robot.name} has no leader arm: give leader_arm=<name>")
    try:
        return load_motors(resolve_asset(la.path))
    except (FileNotFoundError, ValueError) as err:
        raise ArmsConfigError(str(err).splitlines()[0]) from None


def joint_limits(cfg, motors: LeaderMotors, arm: str) -> tuple[JointLimits, Optional[float]]:
    """Per-joint current limits (mA) and damping for one arm, and the gripper's current limit."""
    a = cfg.modules.arms
    table = cfg.gains.leader_arms.get(motors.name)
    n = motors.dof
    actuated = [j.actuated for j in motors.joints]
    kt = [j.torque_per_current for j in motors.joints]
    if a.current_limits == "leader":
        gravity = [j.current_limit_ma for j in motors.joints]
        gripper = motors.gripper.current_limit_ma if motors.gripper else None
    elif a.current_limits == "gains":
        if table is None:
            raise ArmsConfigError(f"gains={cfg.gains.name} has no table for leader arm {motors.name} "
                                  f"(use modules.arms.current_limits=leader)")
        gravity = list(table.current_limit_ma)[:n]
        gripper = table.current_limit_ma[n] if len(table.current_limit_ma) > n else None
        for j, limit in zip(motors.joints, gravity):
            if j.actuated and limit is None:
                raise ArmsConfigError(f"gains={cfg.gains.name}: joint {j.name} of {motors.name} is actuated but "
                                      f"its current limit is null")
    else:
        raise ArmsConfigError(f"modules.arms.current_limits must be gains or leader, not {a.current_limits!r}")
    # never above what the servo's Current Limit register can hold
    capped = []
    for j, limit in zip(motors.joints, gravity):
        cap = j.max_current_register * j.current_unit_ma
        capped.append(None if limit is None else min(float(limit), cap))
    contact = list(table.contact_current_limit_ma)[:n] if (table is not None and haptics_enabled(cfg)) else []
    damping = list(table.damping)[:n] if table is not None else []
    limits = JointLimits.build(actuated, kt, capped, contact, damping)
    # the register must allow gravity + contact budget
    total = limits.total_limit_ma
    for i, j in enumerate(motors.joints):
        if j.actuated:
            total[i] = min(total[i], j.max_current_register * j.current_unit_ma)
    limits.contact_limit_ma = np.maximum(total - limits.gravity_limit_ma, 0.0)
    return limits, gripper


def default_mapping(cfg, motors: LeaderMotors, arm: str) -> ArmMapping:
    from modpack.robots.model import RobotModel

    group = RobotModel(cfg.robot).groups[arm]
    lo = [j.lower for j in motors.joints]
    hi = [j.upper for j in motors.joints]
    sign = mirror_signs(lo, hi, group.lower, group.upper) if None not in lo + hi else np.ones(motors.dof)
    g = cfg.robot.groups[arm].gripper
    return ArmMapping(direction=np.array([j.direction for j in motors.joints], float),
                      zero_offset=np.array([j.zero_offset for j in motors.joints], float),
                      follower_sign=sign, follower_offset=np.zeros(motors.dof),
                      gripper_lower=g.lower if g else 0.0, gripper_upper=g.upper if g else 0.0)


def leader_backend(cfg) -> str:
    """"sim" (the emulator) or "dynamixel" (real servos): leader_arm.backend, where "auto" means
    the real servos with operator=hardware and the emulator with operator=scripted."""
    backend = str(cfg.leader_arm.backend)
    if backend == "auto":
        return "sim" if cfg.operator.kind == "scripted" else "dynamixel"
    return backend


def emulated(cfg) -> bool:
    """Whether the leader arms are the emulator's (their calibration then lives apart from the
    real arms', see calibration.calibration_file)."""
    return leader_backend(cfg) == "sim"


def calibration_file(cfg, leader_arm: Optional[str] = None) -> Path:
    """The leader arm's calibration file for this run: modules.arms.calibration_dir when set,
    else the standard place for real or emulated arms (moving a file from the old place)."""
    name = leader_arm or str(cfg.leader_arm.name)
    return calibration.calibration_file(cfg.modules.arms.calibration_dir, name, emulated(cfg))


def missing_ports(cfg) -> list[str]:
    """The arms whose serial port the real leader arms need but the config does not give."""
    if leader_backend(cfg) != "dynamixel":
        return []
    return [arm for arm in leader_arms(cfg) if not cfg.leader_arm.ports.get(arm)]


def arm_mappings(cfg, motors: LeaderMotors, arms: list[str]) -> tuple[dict[str, ArmMapping], dict, str]:
    """Mappings per arm, the calibrations they came from, and a few words on the source."""
    path = calibration_file(cfg, motors.name)
    defaults = {arm: default_mapping(cfg, motors, arm) for arm in arms}
    if not path.is_file():
        if leader_backend(cfg) == "dynamixel":
            raise ArmsConfigError(f"no calibration at {path}: run `modpack calibrate arms leader_arm={motors.name}` first")
        return defaults, {}, "uncalibrated (emulated servos: offsets from motors.yaml)"
    try:
        cals = calibration.load(path, motors.name, motors.dof)
    except calibration.CalibrationError as err:
        raise ArmsConfigError(str(err)) from None
    out = {}
    for arm in arms:
        if arm not in cals:
            raise ArmsConfigError(f"{path} has no calibration for {arm}: recalibrate")
        m = cals[arm].mapping
        d = defaults[arm]
        m.gripper_lower, m.gripper_upper = d.gripper_lower, d.gripper_upper
        out[arm] = m
    return out, cals, f"calibrated ({path})"


def follower_home(cfg, arm: str) -> np.ndarray:
    from modpack.robots.model import RobotModel

    group = RobotModel(cfg.robot).groups[arm]
    return np.asarray(cfg.robot.groups[arm].home, float).clip(group.lower, group.upper)


def emulator_options(cfg, motors: LeaderMotors, arms: list[str], mappings: dict[str, ArmMapping],
                     expert_bus: Optional[dict] = None):
    """The emulator for leader.backend=sim: leaders start at the follower's home pose (where
    an operator would put them), with the scripted hand on when operator=scripted. The hand
    holds them there until the module tracks, as an operator waits for the robot to engage:
    a sweep that started with the emulator had moved a leader 0.45 rad away by the time a
    slow start-up got to engage (limit 0.35 rad), and the run was refused. With `expert_bus`
    (child bus settings: the expert operator runs) the hand follows the expert's targets on
    operator/hand/<arm> instead of sweeping."""
    from modpack.bus import keys
    from modpack.leader.emulator import EmulatorOptions

    a = cfg.modules.arms
    scripted = cfg.operator.kind == "scripted" and cfg.operator.scripted is not None and expert_bus is None
    follow = {}
    if expert_bus is not None:
        follow = {"bus": expert_bus, "arms": {arm: {
            "stream": keys.operator_hand_stream(arm), "sign": [float(v) for v in mappings[arm].follower_sign],
            "offset": [float(v) for v in mappings[arm].follower_offset],
            "gripper": [float(mappings[arm].gripper_lower), float(mappings[arm].gripper_upper), _trigger_travel(a, mappings[arm])]}
            for arm in arms}}
    q0 = {arm: mappings[arm].leader_from_follower(follower_home(cfg, arm)).tolist() for arm in arms}
    mounting = {arm: {"direction": [int(x) for x in mappings[arm].direction],
                      "offset": [float(x) for x in mappings[arm].zero_offset], "turns": [0] * motors.dof}
                for arm in arms}
    s = cfg.operator.scripted
    return EmulatorOptions(
        leader=str(motors.folder), arms=list(arms), q0=q0, hand=scripted,
        hand_amplitude=float(s.arm_amplitude) if scripted else 0.0, hand_period=float(s.arm_period) if scripted else 4.0,
        hand_waits=scripted,  # the scripted operator moves once the arms track (module.py starts it)
        hand_stiffness=float(a.sim_hand_stiffness), seed=int(s.seed) if scripted else 0, mounting=mounting,
        # the normal scheduling class, as the loop it answers: a loop of emulated servos does
        # not take SCHED_FIFO (LoopProcess.stall_is_fault); the servo benches ask for both
        friction_scale=float(a.sim_friction_scale), slice_us=_slice_us(cfg), follow=follow)


def _trigger_travel(acfg, m: ArmMapping) -> float:
    """rad from the trigger's open to its closed angle: the calibration's, else gripper_travel."""
    if m.gripper_open is not None and m.gripper_closed is not None:
        return float(m.gripper_closed - m.gripper_open)
    return float(acfg.gripper_travel)


def _slice_us(cfg):
    """The emulated servos answer the loop as promptly as it is scheduled: the same slice."""
    realtime = cfg.get("realtime")
    return realtime.cpu_slice_us if realtime is not None else None
