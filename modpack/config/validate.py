"""Range and consistency checks that a dataclass type alone cannot express.

Every number's own range is the one its schema comment documents, checked by
`modpack.config.ranges.check_numbers`; what is here relates fields to one another (lengths,
choices, names that must exist)."""

from __future__ import annotations

import math

from omegaconf import DictConfig

from modpack.config.ranges import Interval, check_numbers

REPRESENTATION_DIMS = {"se2": 3, "joints": None, "gripper": 1, "xyz_rot6d": 9, "pitch_yaw": 2}


def _fail(where: str, what: str) -> None:
    from modpack.config.compose import ConfigError

    raise ConfigError(f"config: {where}: {what}")


def check_range(where: str, value: float, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> None:
    """One-line ConfigError unless lo <= value <= hi (open ends excluded); None passes. For the
    ranges no field comment can state alone (one element of a list), worded as every range error."""
    if value is None:
        return
    interval = Interval(lo, hi, lo_open, hi_open)
    if interval.excludes(value, lo, hi):
        _fail(where, f"{value} is outside {interval.text(lo, hi)}")


DYNAMIXEL_BAUDRATES = (57600, 115200, 1000000, 2000000, 3000000, 4000000)  # bit/s the X series supports here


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
    check_numbers(cfg)
    if cfg.leader_arm is not None:
        check_choice("leader_arm.backend", cfg.leader_arm.backend, ("auto", "sim", "dynamixel"))
    if cfg.leader_arm is not None and cfg.leader_arm.baudrate not in DYNAMIXEL_BAUDRATES:
        _fail("leader_arm.baudrate", f"{cfg.leader_arm.baudrate} is not one of {', '.join(map(str, DYNAMIXEL_BAUDRATES))}")
    bus = cfg.bus
    if bus.mode not in ("peer", "client"):
        _fail("bus.mode", f"'{bus.mode}' is not one of peer, client")
    if bus.mode == "client" and not bus.connect:
        _fail("bus.connect", "client mode needs at least one router endpoint")
    for endpoint in list(bus.listen) + list(bus.connect):
        if not endpoint.startswith(("tcp/", "udp/", "unixsock-stream/", "tls/", "quic/", "ws/")):
            _fail("bus", f"endpoint '{endpoint}' is not a zenoh locator like tcp/192.168.1.20:7447")
    _check_bus_security(bus)
    if cfg.get("record") is not None:
        check_choice("record.image_codec", cfg.record.image_codec, ("jpeg", "jpegxl", "png"))
        check_choice("record.unattended_outcome", cfg.record.unattended_outcome, ("success", "failure"))
        check_choice("record.write_pipeline", cfg.record.write_pipeline, ("zarrs", "zarr"))
    if cfg.get("policy") is not None:
        check_choice("policy.base_anchor", cfg.policy.base_anchor, ("state", "command"))
    if cfg.get("deploy") is not None:
        check_choice("deploy.replay_base", cfg.deploy.replay_base, ("observed", "recorded"))
    if cfg.get("task") is not None and cfg.task.get("sim"):
        _check_task_sim(cfg.task)
    if cfg.operator.kind not in ("scripted", "hardware"):
        _fail("operator.kind", f"'{cfg.operator.kind}' is not one of scripted, hardware")
    if cfg.operator.kind == "scripted" and cfg.operator.scripted is None:
        _fail("operator.scripted", "the scripted operator needs its settings")
    if cfg.leader_arm is not None and cfg.leader_arm.follower != cfg.robot.name:
        _fail("leader_arm", f"'{cfg.leader_arm.name}' replicates robot '{cfg.leader_arm.follower}', not '{cfg.robot.name}'")
    for name, module in cfg.modules.items():
        if module is None:
            continue
        _check_required_modules(name, list(cfg.modules))
        _module_hook(name, module)


def _check_bus_security(bus) -> None:
    """With TLS, every link is TLS (a plain one would skip the certificates) and the files are
    there; access control (commanders) needs the certificates that name the machines."""
    from pathlib import Path

    given = [k for k in ("ca", "cert", "key") if bus.tls.get(k)]
    if given and len(given) < 3:
        missing = next(k for k in ("ca", "cert", "key") if k not in given)
        _fail(f"bus.tls.{missing}", "is not set: TLS needs bus.tls.ca, bus.tls.cert and bus.tls.key (`modpack bus certs`)")
    if bus.commanders and not given:
        _fail("bus.commanders", "needs bus.tls: the commanders are named by their TLS certificates")
    if not given:
        return
    for endpoint in list(bus.listen) + list(bus.connect):
        if not endpoint.startswith("tls/"):
            _fail("bus", f"endpoint '{endpoint}' is not TLS (tls/host:port) while bus.tls is set: it would skip the certificates")
    for field_name in ("ca", "cert", "key"):
        path = Path(str(bus.tls[field_name])).expanduser()
        if not path.is_file():
            _fail(f"bus.tls.{field_name}", f"no file at {path} (`modpack bus certs` makes them)")


def _module_config(name: str):
    """modpack/modules/<name>/config.py, or None for a module without one (a third party's)."""
    import importlib

    try:
        return importlib.import_module(f"modpack.modules.{name}.config")
    except ModuleNotFoundError:
        return None


def _check_required_modules(name: str, selected: list[str]) -> None:
    """A module that works through another (`REQUIRES` in its config.py: haptics drives the arms'
    motors) is refused without it, rather than run and do nothing."""
    needs = [m for m in getattr(_module_config(name), "REQUIRES", ()) if m not in selected]
    if needs:
        want = ",".join(dict.fromkeys([*selected, *needs]))
        _fail(f"modules={name}", f"needs {' and '.join(needs)} (it works through {'them' if len(needs) > 1 else 'it'}): "
                                 f"modules=[{want}]")


def _module_hook(name: str, node) -> None:
    """A module's own range checks: `validate(node)` in modpack/modules/<name>/config.py."""
    hook = getattr(_module_config(name), "validate", None)
    if hook is None:
        return
    try:
        hook(node)
    except ValueError as err:
        from modpack.config.compose import ConfigError

        text = str(err)
        raise ConfigError(f"config: {text}" if text.startswith("modules.") else f"config: modules.{name}: {text}") from None


def _validate_robot(robot: DictConfig) -> None:
    for gname, group in robot.groups.items():
        n = len(group.joints)
        where = f"robot.groups.{gname}"
        for key in ("max_velocity", "max_acceleration", "home", "lower", "upper"):
            values = group.get(key)
            if values is not None and len(values) != n:
                _fail(f"{where}.{key}", f"has {len(values)} values for {n} joints")
    if robot.base is not None:
        if len(robot.base.home) != 3:
            _fail("robot.base.home", f"needs 3 values (x, y, yaw), got {len(robot.base.home)}")
        check_range("robot.base.home[2]", robot.base.home[2], -math.pi, math.pi)
    if robot.head_group is not None and robot.head_group not in robot.groups:
        _fail("robot.head_group", f"'{robot.head_group}' is not a joint group (groups: {', '.join(robot.groups)})")
    for i, contact in enumerate(robot.contacts):
        if contact.group not in robot.groups:
            _fail(f"robot.contacts[{i}].group", f"'{contact.group}' is not a joint group")
        if not robot.groups[contact.group].wrench_sensor:
            _fail(f"robot.contacts[{i}].group", f"'{contact.group}' has no wrench sensor (set wrench_sensor: true)")
        if contact.kind != "spring_plane":
            _fail(f"robot.contacts[{i}].kind", f"'{contact.kind}' is not one of spring_plane")
        if len(contact.point) != 3 or len(contact.normal) != 3:
            _fail(f"robot.contacts[{i}]", "point and normal need 3 values each (m, base frame)")
        if math.hypot(*contact.normal) < 1e-9:
            _fail(f"robot.contacts[{i}].normal", "is zero: the plane needs a direction into free space")
    for name, cam in robot.cameras.items():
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
