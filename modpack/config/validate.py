"""Range and consistency checks that a dataclass type alone cannot express."""

from __future__ import annotations

import math

from omegaconf import DictConfig, OmegaConf

REPRESENTATION_DIMS = {"se2": 3, "joints": None, "gripper": 1, "xyz_rot6d": 9, "pitch_yaw": 2}


def _fail(where: str, what: str) -> None:
    from modpack.config.compose import ConfigError

    raise ConfigError(f"config: {where}: {what}")


def check_range(where: str, value: float, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> None:
    """One-line ConfigError unless lo <= value <= hi (open ends excluded); None passes. Modules' own
    `validate(node)` hooks use it too, so every range error reads the same."""
    if value is None:
        return
    bad = not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo) or (hi_open and value == hi)
    if bad:
        interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        _fail(where, f"{value} is outside {interval}")


#: Ranges of numeric fields (as their schema comments give them): field -> (lo, hi, lo_open, hi_open).
#: A list value is checked element by element.
_INF = math.inf
RANGES = {
    "realtime": {"cpu_wake_latency_us": (0, 100000, False, False), "cpu_slice_us": (100, 100000, False, False)},
    "bus": {"shm_pool_mb": (4, 4096, False, False), "shm_threshold": (1024, 1e9, False, False)},
    "robot.base": {"max_linear_velocity": (0, 3, True, False), "max_angular_velocity": (0, 6, True, False),
                   "max_linear_acceleration": (0, 10, True, False), "max_angular_acceleration": (0, 20, True, False),
                   "max_target_distance": (0, 10, True, False)},
    "operator.scripted": {"rate_hz": (1, 2000, False, False), "arm_amplitude": (0, 1.5, False, False),
                          "arm_period": (0, 120, True, False), "base_side": (0, 10, False, False),
                          "base_speed": (0, 2, True, False), "head_amplitude": (0, 1.5, False, False),
                          "head_period": (0, 120, True, False), "seed": (0, _INF, False, False)},
    "task": {"obs_rate_hz": (0, 60, True, False), "max_episode_s": (0, 3600, True, False)},
    "policy": {"horizon": (1, 256, False, False), "n_action_steps": (1, 256, False, False),
               "n_obs_steps": (1, 16, False, False), "num_inference_steps": (1, 1000, False, False),
               "num_train_timesteps": (1, 10000, False, False), "n_layer": (1, 64, False, False),
               "n_head": (1, 64, False, False), "n_emb": (16, 4096, False, False), "lr": (0, 1, True, False),
               "batch_size": (1, 4096, False, False), "epochs": (1, 100000, False, False)},
    "gains": {"haptic_gain": (0, 5, False, False)},
    "record": {"image_quality": (1, 100, False, False), "flush_interval": (0, 60, True, False),
               "min_free_gb": (0, 1e6, False, False), "camera_writers": (1, 16, False, False),
               "shard_seconds": (1, 600, False, False), "stall_timeout": (0, 60, True, False),
               "settle_time": (0, 60, False, False), "close_timeout": (0, 600, True, False)},
    "leader_arm": {"dof": (1, 10, False, False)},
}
CAMERA_RANGES = {"width": (16, 4096, False, False), "height": (16, 4096, False, False), "rate_hz": (0, 120, True, False)}
CONTACT_RANGES = {"stiffness": (0, 1e5, False, False), "damping": (0, 1e4, False, False)}
DYNAMIXEL_BAUDRATES = (57600, 115200, 1000000, 2000000, 3000000, 4000000)  # bit/s the X series supports here


def check_ranges(node, where: str, table: dict) -> None:
    """`check_range` for every field of `node` named in `table`; a null node or field passes."""
    if node is None:
        return
    for key, (lo, hi, lo_open, hi_open) in table.items():
        value = node.get(key)
        if OmegaConf.is_list(value) or isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                check_range(f"{where}.{key}[{i}]", v, lo, hi, lo_open, hi_open)
        else:
            check_range(f"{where}.{key}", value, lo, hi, lo_open, hi_open)


def check_choice(where: str, value, choices) -> None:
    """One line when `value` is not one of `choices`."""
    if value not in choices:
        _fail(where, f"{value!r} is not one of {', '.join(map(str, choices))}")


def _check_task_sim(task) -> None:
    """A task's `sim:` block against its class's Params (a typo or a wrong type: one line)."""
    from modpack.runtime import registry

    if task.name not in registry.tasks.names():
        return
    from modpack.tasks.base import TaskConfigError

    try:
        registry.tasks.get(task.name)(task)
    except TaskConfigError as err:
        _fail(f"task={task.name}", str(err))


def validate(cfg: DictConfig) -> None:
    _validate_robot(cfg.robot)
    for where, table in RANGES.items():
        check_ranges(OmegaConf.select(cfg, where), where, table)
    for name, arm_scale in cfg.gains.haptic_arm_scale.items():
        check_range(f"gains.haptic_arm_scale.{name}", arm_scale, 0, 2)
    if cfg.leader_arm is not None and cfg.leader_arm.baudrate not in DYNAMIXEL_BAUDRATES:
        _fail("leader_arm.baudrate", f"{cfg.leader_arm.baudrate} is not one of {', '.join(map(str, DYNAMIXEL_BAUDRATES))}")
    bus = cfg.bus
    if bus.mode not in ("peer", "client"):
        _fail("bus.mode", f"'{bus.mode}' is not one of peer, client")
    if bus.mode == "client" and not bus.connect:
        _fail("bus.connect", "client mode needs at least one router endpoint")
    check_range("bus.command_timeout", bus.command_timeout, 0, 5, lo_open=True)
    check_range("bus.ready_timeout", bus.ready_timeout, 0, 600, lo_open=True)
    for endpoint in list(bus.listen) + list(bus.connect):
        if not endpoint.startswith(("tcp/", "udp/", "unixsock-stream/", "tls/", "quic/", "ws/")):
            _fail("bus", f"endpoint '{endpoint}' is not a zenoh locator like tcp/192.168.1.20:7447")
    if cfg.duration is not None:
        check_range("duration", cfg.duration, 0, 86400, lo_open=True)
    if cfg.get("episodes") is not None:
        check_range("episodes", cfg.episodes, 1, 100000)
    if cfg.get("record") is not None:
        check_choice("record.image_codec", cfg.record.image_codec, ("jpeg", "jpegxl", "png"))
        check_choice("record.unattended_outcome", cfg.record.unattended_outcome, ("success", "failure"))
    if cfg.get("task") is not None and cfg.task.get("sim"):
        _check_task_sim(cfg.task)
    if cfg.operator.kind not in ("scripted", "hardware"):
        _fail("operator.kind", f"'{cfg.operator.kind}' is not one of scripted, hardware")
    if cfg.operator.kind == "scripted" and cfg.operator.scripted is None:
        _fail("operator.scripted", "the scripted operator needs its settings")
    check_range("gains.ema_alpha", cfg.gains.ema_alpha, 0, 1, hi_open=True)
    check_range("gains.gravity_scale", cfg.gains.gravity_scale, 0, 1.5)
    check_range("gains.haptic_rate_limit", cfg.gains.haptic_rate_limit, 0, 1000, lo_open=True)
    if cfg.policy is not None and cfg.policy.n_action_steps > cfg.policy.horizon:
        _fail("policy.n_action_steps", f"{cfg.policy.n_action_steps} is more than the horizon {cfg.policy.horizon}")
    if cfg.leader_arm is not None and cfg.leader_arm.follower != cfg.robot.name:
        _fail("leader_arm", f"'{cfg.leader_arm.name}' replicates robot '{cfg.leader_arm.follower}', not '{cfg.robot.name}'")
    for name, module in cfg.modules.items():
        if module is None:
            continue
        if "rate_hz" in module:
            check_range(f"modules.{name}.rate_hz", module.rate_hz, 10, 2000)
        _module_hook(name, module)


def _module_hook(name: str, node) -> None:
    """A module's own range checks: `validate(node)` in modpack/modules/<name>/config.py."""
    import importlib

    try:
        hook = getattr(importlib.import_module(f"modpack.modules.{name}.config"), "validate", None)
    except ModuleNotFoundError:
        return
    if hook is None:
        return
    try:
        hook(node)
    except ValueError as err:
        from modpack.config.compose import ConfigError

        text = str(err)
        raise ConfigError(f"config: {text}" if text.startswith("modules.") else f"config: modules.{name}: {text}") from None


def _validate_robot(robot: DictConfig) -> None:
    check_range("robot.bridge.rate_hz", robot.bridge.rate_hz, 50, 2000)
    check_range("robot.bridge.state_rate_hz", robot.bridge.state_rate_hz, 0, robot.bridge.rate_hz, lo_open=True)
    for gname, group in robot.groups.items():
        n = len(group.joints)
        where = f"robot.groups.{gname}"
        for key in ("max_velocity", "max_acceleration", "home", "lower", "upper"):
            values = group.get(key)
            if values is not None and len(values) != n:
                _fail(f"{where}.{key}", f"has {len(values)} values for {n} joints")
        for i, v in enumerate(group.max_velocity):
            check_range(f"{where}.max_velocity[{i}]", v, 0, 20, lo_open=True)
        for i, a in enumerate(group.max_acceleration):
            check_range(f"{where}.max_acceleration[{i}]", a, 0, 200, lo_open=True)
        if group.gripper is not None:
            g = group.gripper
            if not (0 <= g.lower < g.upper):
                _fail(f"{where}.gripper", f"needs 0 <= lower < upper (got {g.lower}, {g.upper})")
            check_range(f"{where}.gripper.home", g.home, g.lower, g.upper)
            check_range(f"{where}.gripper.max_velocity", g.max_velocity, 0, _INF, lo_open=True)
    if robot.head_group is not None and robot.head_group not in robot.groups:
        _fail("robot.head_group", f"'{robot.head_group}' is not a joint group (groups: {', '.join(robot.groups)})")
    for i, contact in enumerate(robot.contacts):
        if contact.group not in robot.groups:
            _fail(f"robot.contacts[{i}].group", f"'{contact.group}' is not a joint group")
        if not robot.groups[contact.group].wrench_sensor:
            _fail(f"robot.contacts[{i}].group", f"'{contact.group}' has no wrench sensor (set wrench_sensor: true)")
        if contact.kind != "spring_plane":
            _fail(f"robot.contacts[{i}].kind", f"'{contact.kind}' is not one of spring_plane")
        check_ranges(contact, f"robot.contacts[{i}]", CONTACT_RANGES)
        if len(contact.point) != 3 or len(contact.normal) != 3:
            _fail(f"robot.contacts[{i}]", "point and normal need 3 values each (m, base frame)")
        if math.hypot(*contact.normal) < 1e-9:
            _fail(f"robot.contacts[{i}].normal", "is zero: the plane needs a direction into free space")
    for name, cam in robot.cameras.items():
        check_ranges(cam, f"robot.cameras.{name}", CAMERA_RANGES)
        if cam.mount != "base" and cam.mount not in robot.groups:
            _fail(f"robot.cameras.{name}.mount", f"'{cam.mount}' is neither 'base' nor a joint group")
    for i, seg in enumerate(robot.action):
        where = f"robot.action[{i}] ({seg.name})"
        if seg.representation not in REPRESENTATION_DIMS:
            _fail(where, f"representation '{seg.representation}' is not one of {', '.join(REPRESENTATION_DIMS)}")
        source_group = seg.source.split(".")[0]
        if seg.source not in ("base", "head_pose") and source_group not in robot.groups:
            _fail(where, f"source '{seg.source}' is neither base, head_pose nor a joint group")
        if seg.source.endswith(".gripper") and robot.groups[source_group].gripper is None:
            _fail(where, f"source '{seg.source}' names a gripper, but group '{source_group}' has none")
        expected = REPRESENTATION_DIMS[seg.representation]
        if expected is None:
            expected = len(robot.groups[source_group].joints)
        if seg.dim != expected:
            _fail(where, f"dim is {seg.dim} but {seg.representation} of {seg.source} has {expected}")
