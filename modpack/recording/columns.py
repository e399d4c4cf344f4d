"""How a bus message becomes rows of arrays: one column per field, plus the stream's clock.

Every stream gets `t` (the sender's monotonic capture stamp, s: a frame's `capture_stamp`,
else the message's own stamp), `seq` (the sender's sequence number) and `recv` (monotonic
time the writer received it, s; `recv - t` is the input's age at capture). Numeric, bool and
array fields become one column each, named after the field; string fields become UTF-8
columns. A field whose shape changes inside an episode keeps its first shape: a row that does
not fit is stored as NaN (or 0) and counted in the stream's health as `shape_changes`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from modpack.bus.codec import Message

CLOCK_COLUMNS = ("t", "seq", "recv")
#: fields of every message that the clock columns already hold, and its sender's name (the bus
#: sets it on arrival: one value for a whole stream, not data)
_HEADER_FIELDS = {"seq", "stamp", "source"}
#: an image column: chunked one frame a chunk, through the image codec
IMAGE_FIELDS = {"image"}
#: a depth column: one frame a chunk, lossless
DEPTH_FIELDS = {"depth"}


@dataclass(frozen=True)
class Column:
    name: str
    dtype: np.dtype
    shape: tuple  # per-row shape
    kind: str  # "clock", "value", "image", "depth", "text"


def message_fields(msg_type: type[Message]) -> list[str]:
    return [f.name for f in dataclasses.fields(msg_type) if f.name not in _HEADER_FIELDS]


def columns_for(msg: Message) -> list[Column]:
    """The columns of a stream, from its first message."""
    cols = [Column("t", np.dtype("float64"), (), "clock"), Column("seq", np.dtype("int64"), (), "clock"),
            Column("recv", np.dtype("float64"), (), "clock")]
    for name in message_fields(type(msg)):
        if name == "capture_stamp":
            continue  # it is `t`
        value = getattr(msg, name)
        if isinstance(value, str):
            cols.append(Column(name, np.dtype("O"), (), "text"))
        elif isinstance(value, np.ndarray):
            kind = "image" if name in IMAGE_FIELDS else "depth" if name in DEPTH_FIELDS else "value"
            cols.append(Column(name, value.dtype, value.shape, kind))
        elif isinstance(value, (bool, np.bool_)):
            cols.append(Column(name, np.dtype("bool"), (), "value"))
        elif isinstance(value, (int, np.integer)):
            cols.append(Column(name, np.dtype("int64"), (), "value"))
        else:
            cols.append(Column(name, np.dtype("float64"), (), "value"))
    return cols


def capture_time(msg: Message) -> float:
    return float(getattr(msg, "capture_stamp", msg.stamp))


def _fill(dtype: np.dtype):
    return np.nan if dtype.kind == "f" else 0


def stack(columns: list[Column], rows: list[tuple[Message, float]]) -> tuple[dict[str, np.ndarray], int]:
    """Column arrays for `rows` of (message, receive time); returns them and how many rows had
    a field whose shape no longer matched the column's."""
    n = len(rows)
    out: dict[str, np.ndarray] = {}
    mismatched: set[int] = set()
    for col in columns:
        if col.name == "t":
            out["t"] = np.fromiter((capture_time(m) for m, _ in rows), np.float64, n)
        elif col.name == "seq":
            out["seq"] = np.fromiter((m.seq for m, _ in rows), np.int64, n)
        elif col.name == "recv":
            out["recv"] = np.fromiter((r for _, r in rows), np.float64, n)
        elif col.kind == "text":
            out[col.name] = np.array([str(getattr(m, col.name)) for m, _ in rows], dtype=object)
        elif col.shape == ():
            out[col.name] = np.array([getattr(m, col.name) for m, _ in rows], dtype=col.dtype)
        else:
            values = [getattr(m, col.name) for m, _ in rows]
            try:
                out[col.name] = np.stack(values).astype(col.dtype, copy=False)
                if out[col.name].shape[1:] != col.shape:
                    raise ValueError
            except ValueError:
                block = np.full((n, *col.shape), _fill(col.dtype), col.dtype)
                for i, v in enumerate(values):
                    if np.shape(v) == col.shape:
                        block[i] = v
                    else:
                        mismatched.add(i)
                out[col.name] = block
    return out, len(mismatched)
