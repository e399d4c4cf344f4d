"""The documented range of every numeric config field, read from its schema comment, and
the compose-time check that every number in a config is finite and inside it.

Every schema field carries a comment with its unit and range (`# m/s, ...; (0, 3]`). That
comment is the one place a range is written: `documented_ranges(Schema)` reads the comments
of a dataclass's fields from its source, and `check_numbers(cfg)` walks a composed config,
finds each node's schema through OmegaConf's structured types, and checks every number in it
(element by element for lists, at any depth) against its field's range. A float without a
documented range is still checked to be finite. So a range written in a comment cannot drift
from the check, and a new field is checked as soon as its comment says its range.

Range syntax (the last one in the comment wins): an interval `[lo, hi]`, `(lo, hi]`, ... whose
ends are numbers, `pi`, `inf` (with an optional minus sign), a sibling field's name (`(0,
rate_hz]`) or a dotted path from the config's root (`[1, leader_arm.dof]`); or `>= x`, `> x`.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import io
import math
import re
import textwrap
import tokenize
from dataclasses import dataclass
from typing import Iterator, Optional, Union

from omegaconf import DictConfig, ListConfig, OmegaConf

Bound = Union[float, str]  # a number, or a field name / dotted path resolved at check time

_NUMBER = r"-?(?:\d+(?:\.\d*)?(?:e[+-]?\d+)?|pi|inf)"
_NAME = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
_BOUND = rf"(?:{_NUMBER}|{_NAME})"
_INTERVAL = re.compile(rf"([\[(])\s*({_BOUND})\s*,\s*({_BOUND})\s*([\])])")
_FLOOR = re.compile(rf"(>=|>)\s*({_NUMBER}|{_NAME})(?![\w.])")


@dataclass(frozen=True)
class Interval:
    lo: Bound = -math.inf
    hi: Bound = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def excludes(self, value: float, lo: float, hi: float) -> bool:
        """Whether `value` is outside [lo, hi] with this interval's open ends (or not finite)."""
        return (not math.isfinite(value) or value < lo or value > hi
                or (self.lo_open and value == lo) or (self.hi_open and value == hi))

    def text(self, lo: float, hi: float) -> str:
        return f"{'(' if self.lo_open else '['}{_show(lo)}, {_show(hi)}{')' if self.hi_open else ']'}"


def _show(x: float) -> str:
    return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:g}"


def _bound(text: str, names: frozenset[str]) -> Optional[Bound]:
    """A number, or a name this field's dataclass has (or a dotted path); None if neither
    (then the parenthesis was prose, like "(x, y)")."""
    sign, body = (-1.0, text[1:]) if text.startswith("-") else (1.0, text)
    if body == "pi":
        return sign * math.pi
    if body == "inf":
        return sign * math.inf
    try:
        return sign * float(body)
    except ValueError:
        pass
    return text if sign > 0 and (text in names or "." in text) else None


def parse_range(comment: str, names: frozenset[str] = frozenset()) -> Optional[Interval]:
    """The range a field comment documents (the last interval in it), or None."""
    found: list[tuple[int, Interval]] = []
    for m in _INTERVAL.finditer(comment):
        lo, hi = _bound(m.group(2), names), _bound(m.group(3), names)
        if lo is not None and hi is not None:
            found.append((m.start(), Interval(lo, hi, m.group(1) == "(", m.group(4) == ")")))
    for m in _FLOOR.finditer(comment):
        lo = _bound(m.group(2), names)
        if lo is not None:
            found.append((m.start(), Interval(lo=lo, lo_open=m.group(1) == ">")))
    return max(found, key=lambda f: f[0])[1] if found else None


@functools.lru_cache(maxsize=None)
def field_comments(schema: type) -> dict[str, str]:
    """Each field of a dataclass and the comment on its line, read from the source."""
    try:
        source = textwrap.dedent(inspect.getsource(schema))
    except (OSError, TypeError):
        return {}
    comments = {tok.start[0]: tok.string.lstrip("#").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    out = {}
    for node in ast.parse(source).body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            text = comments.get(node.end_lineno) or comments.get(node.lineno)
            if text:
                out[node.target.id] = text
    return out


@functools.lru_cache(maxsize=None)
def documented_ranges(schema: type) -> dict[str, Interval]:
    """Field name -> documented range, for the fields of `schema` whose comment gives one."""
    if not dataclasses.is_dataclass(schema):
        return {}
    names = frozenset(f.name for f in dataclasses.fields(schema))
    out = {}
    for name, comment in field_comments(schema).items():
        interval = parse_range(comment, names)
        if interval is not None:
            out[name] = interval
    return out


@dataclass(frozen=True)
class Number:
    """One number of a composed config: where it is, its value and its field's range."""

    where: str  # e.g. robot.groups.left_arm.home[0]
    value: Union[int, float]
    interval: Optional[Interval]
    node: DictConfig  # the node whose field holds it (named bounds resolve there)
    index: Optional[int] = None  # its place in a list field: a list-valued bound gives its element there


def numbers(cfg: DictConfig) -> Iterator[Number]:
    """Every number of a composed config (bools excluded), with its documented range."""
    yield from _walk_node(cfg, "")


def _walk_node(node: DictConfig, where: str, inherited: Optional[Interval] = None) -> Iterator[Number]:
    """A schema's node checks each field against its own range; a plain dict field (such as
    `haptic_arm_scale: Dict[str, float]`) passes its field's range on to its values."""
    ranges = documented_ranges(OmegaConf.get_type(node) or object)
    for key in node.keys():
        path = f"{where}.{key}" if where else str(key)
        yield from _walk_value(node[key], path, ranges.get(key, inherited), node, None)


def _walk_value(value, where: str, interval: Optional[Interval], owner: DictConfig,
                index: Optional[int]) -> Iterator[Number]:
    if isinstance(value, DictConfig):
        yield from _walk_node(value, where, interval)
    elif isinstance(value, (ListConfig, list, tuple)):
        for i, item in enumerate(value):
            yield from _walk_value(item, f"{where}[{i}]", interval, owner, i)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield Number(where, value, interval, owner, index)


def resolve(bound: Bound, number: Number, root: DictConfig) -> Optional[float]:
    """A bound's number: itself, or a sibling field's value or a dotted path's from the root
    (a list's element at the number's own index: `home` in `[lower, upper]`). None when that
    field is null (then the bound is not checked here)."""
    if not isinstance(bound, str):
        return bound
    value = OmegaConf.select(root, bound) if "." in bound else number.node.get(bound)
    if isinstance(value, (ListConfig, list, tuple)):
        value = value[number.index] if number.index is not None and number.index < len(value) else None
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def problem(number: Number, root: DictConfig) -> Optional[str]:
    """Why a number is not allowed ("nan is not a finite number", "-5 is outside [0, 5]"), or None."""
    value = number.value
    if isinstance(value, float) and not math.isfinite(value):
        return f"{value} is not a finite number"
    iv = number.interval
    if iv is None:
        return None
    lo, hi = resolve(iv.lo, number, root), resolve(iv.hi, number, root)
    lo = -math.inf if lo is None else lo
    hi = math.inf if hi is None else hi
    if iv.excludes(value, lo, hi):
        return f"{value} is outside {iv.text(lo, hi)}"
    return None


def check_numbers(cfg: DictConfig) -> None:
    """One-line ConfigError for the first number of `cfg` that is not finite or is outside its
    field's documented range."""
    from modpack.config.compose import ConfigError

    for number in numbers(cfg):
        why = problem(number, cfg)
        if why:
            raise ConfigError(f"config: {number.where}: {why}")
