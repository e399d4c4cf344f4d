"""Every number a config accepts is finite and inside the range its schema comment documents,
element by element, checked when the config is composed (modpack.config.ranges).

The property test takes every number of two fully composed configs (both robots, every
module, a task, recording, a policy, the scripted operator) and sets it, one at a time, to a
value hypothesis picks: not finite, just outside its documented range, or inside it. The first
two must be refused with the one line naming that number; the third must compose."""

from __future__ import annotations

import dataclasses
import math
import re
import typing

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from omegaconf import DictConfig

from modpack.config import compose
from modpack.config.compose import ConfigError
from modpack.config.ranges import Interval, documented_ranges, numbers, parse_range, resolve
from modpack.config.schema import ModpackConfig
from modpack.config.store import module_schemas
from modpack.config.validate import validate
from modpack.runtime import registry

FULL = ["modules=[arms,base,head,haptics]", "task=cloth", "record=default", "policy=diffusion", "operator=scripted"]


@pytest.mark.parametrize("comment,expected", [
    ("m/s, holonomic base speed limit in x and y; (0, 3]", Interval(0.0, 3.0, True, False)),
    ("unitless smoothing factor of the two cascaded EMA filters; [0, 1)", Interval(0.0, 1.0, False, True)),
    ("rad, URDF root orientation (roll, pitch, yaw) in the base frame; 3 values in [-pi, pi]",
     Interval(-math.pi, math.pi)),
    ("Hz, bridge control loop (commands in, state out); [50, 2000]", Interval(50.0, 2000.0)),
    ("configurations sampled; [100, 1e7]", Interval(100.0, 1e7)),
    ("random seed of the script; >= 0", Interval(lo=0.0)),
    ("m, fully open finger opening; > lower", Interval(lo="lower", lo_open=True)),
    ("Hz, joint state publication; (0, rate_hz]", Interval(0.0, "rate_hz", True, False)),
    ("1-based joints; each in [1, leader_arm.dof]", Interval(1.0, "leader_arm.dof")),
    ("mA, gripper current; [0, 5000]; 0 leaves it passive", Interval(0.0, 5000.0)),
    ("m, rack centre (x, y); the robot turns right to face it; any values", None),  # prose, not a range
    ("m, half inner size (x, y); each in (0.05, 1]", Interval(0.05, 1.0, True, False)),
])
def test_a_comment_documents_its_range(comment, expected):
    assert parse_range(comment, frozenset({"lower", "upper", "rate_hz"})) == expected


def _schemas():
    """Every dataclass a config can hold: the top level's, the modules', and the tasks' Params."""
    seen, todo = [], [ModpackConfig, *module_schemas().values(),
                      *(registry.tasks.get(name).Params for name in registry.tasks.names())]
    while todo:
        cls = todo.pop()
        if cls in seen:
            continue
        seen.append(cls)
        for f in dataclasses.fields(cls):
            for arg in _types_in(typing.get_type_hints(cls)[f.name]):
                if dataclasses.is_dataclass(arg):
                    todo.append(arg)
    return seen


def _types_in(hint):
    yield hint
    for arg in typing.get_args(hint):
        yield from _types_in(arg)


def _is_numeric(hint) -> bool:
    return any(t in (int, float) for t in _types_in(hint))


#: Numeric fields whose constraint is not an interval of their own; each is checked elsewhere.
NO_INTERVAL = {
    "JointGroupConfig.lower": "inside the URDF's limits: checked when the robot model loads",
    "BaseConfig.home": "x, y any; the yaw within +-pi (validate._validate_robot)",
    "VirtualContactConfig.normal": "any nonzero direction (validate._validate_robot)",
    "ActionSegmentConfig.dim": "fixed by the representation and source (validate._validate_robot)",
    "LeaderArmConfig.baudrate": "one of the Dynamixel rates (validate.DYNAMIXEL_BAUDRATES)",
    "ScriptedPhoneConfig.operator_offset": "|p_u| <= 1 (the base module's validate hook)",
    "ScriptedPhoneConfig.start_pose": "any pose in the WebXR session frame",
    "BaseModuleConfig.operator_offset": "|p_u| <= 1 (the base module's validate hook)",
    "HeadModuleConfig.basis": "a rotation matrix (the head module's validate hook)",
    "BoxParams.box_x": "an ordered pair of start offsets",
    "BoxParams.box_y": "an ordered pair of start offsets",
    "BoxParams.rack_pos": "any place in the room",
    "ClothParams.cloth_x": "an ordered pair of start offsets",
    "ClothParams.cloth_y": "an ordered pair of start offsets",
    "ClothParams.cloth_yaw": "an ordered pair of start yaws",
}


def test_every_numeric_field_documents_its_range():
    missing = []
    for cls in _schemas():
        hints = typing.get_type_hints(cls)
        ranges = documented_ranges(cls)
        for f in dataclasses.fields(cls):
            name = f"{cls.__name__}.{f.name}"
            if _is_numeric(hints[f.name]) and f.name not in ranges and name not in NO_INTERVAL:
                missing.append(name)
    assert not missing, f"numeric fields whose comment gives no range (write one, e.g. '; (0, 10]'): {missing}"
    assert len(_schemas()) > 25  # the walk reached the nested schemas


@pytest.fixture(scope="module")
def configs():
    return {robot: compose([f"robot={robot}", *FULL]) for robot in ("arx5", "rby1m")}


def _path(where: str) -> list:
    return [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", where)]


def _get(cfg: DictConfig, where: str):
    node = cfg
    for key in _path(where):
        node = node[key]
    return node


def _set(cfg: DictConfig, where: str, value) -> None:
    *parents, last = _path(where)
    node = cfg
    for key in parents:
        node = node[key]
    node[last] = value


def _bounds(number, cfg):
    iv = number.interval
    lo, hi = resolve(iv.lo, number, cfg), resolve(iv.hi, number, cfg)
    return (-math.inf if lo is None else lo), (math.inf if hi is None else hi)


def _bound_names(cfg) -> set[str]:
    """Fields another field's range refers to: changing one of them moves that range."""
    names = set()
    for number in numbers(cfg):
        for bound in (number.interval.lo, number.interval.hi) if number.interval else ():
            if isinstance(bound, str):
                names.add(bound.rsplit(".", 1)[-1])
    return names


@st.composite
def a_change(draw, cfg):
    """(where, value, allowed): one number of cfg and a new value for it."""
    candidates = [n for n in numbers(cfg) if isinstance(n.value, float) or n.interval is not None]
    number = draw(st.sampled_from(candidates))
    is_int = isinstance(number.value, int)
    kinds = ["outside", "inside"] if number.interval is not None else []
    if not is_int:
        kinds.append("not finite")
    kind = draw(st.sampled_from(kinds))
    if kind == "not finite":
        return number.where, draw(st.sampled_from([math.nan, math.inf, -math.inf])), False
    lo, hi = _bounds(number, cfg)
    iv = number.interval
    if kind == "outside":
        sides = [s for s, edge in (("below", lo), ("above", hi)) if math.isfinite(edge)]
        if not sides:
            return number.where, number.value, True
        side = draw(st.sampled_from(sides))
        edge, sign, is_open = (lo, -1, iv.lo_open) if side == "below" else (hi, 1, iv.hi_open)
        step = draw(st.integers(0 if is_open else 1, 1000)) if is_int else \
            draw(st.floats(0.0 if is_open else 1e-6, 1e6)) * max(1.0, abs(edge))
        value = edge + sign * step
        if is_int:
            if not float(value).is_integer():
                return number.where, number.value, True
            value = int(value)
        return number.where, value, False
    if number.where.rsplit(".", 1)[-1].split("[")[0] in _bound_names(cfg):
        return number.where, number.value, True  # moving it would move another field's range
    low = lo if math.isfinite(lo) else -1e3
    high = hi if math.isfinite(hi) else max(low, 0) + 1e3
    if is_int:
        first, last = math.ceil(low) + (1 if iv.lo_open and float(low).is_integer() else 0), \
            math.floor(high) - (1 if iv.hi_open and float(high).is_integer() else 0)
        return number.where, draw(st.integers(first, last)), True
    value = draw(st.floats(low, high, exclude_min=iv.lo_open or not math.isfinite(lo),
                           exclude_max=iv.hi_open or not math.isfinite(hi)))
    return number.where, value, True


@pytest.mark.parametrize("robot", ["arx5", "rby1m"])
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_every_number_is_finite_and_inside_its_documented_range(configs, robot, data):
    base = configs[robot]
    where, value, allowed = data.draw(a_change(base))
    before = _get(base, where)
    _set(base, where, value)
    try:
        if allowed:
            validate(base)
        else:
            with pytest.raises(ConfigError) as err:
                validate(base)
            line = str(err.value)
            assert "\n" not in line and line.startswith(f"config: {where}: "), (where, value, line)
    finally:
        _set(base, where, before)  # the composed config is shared by the examples


def test_a_task_sim_number_outside_its_range_is_one_line():
    with pytest.raises(ConfigError, match=r"^config: task=cloth: task\.sim\.cloth_mass: -1\.0 is outside \(0, 2\]$"):
        compose(["robot=rby1m", "task=cloth", "+task.sim.cloth_mass=-1"])
