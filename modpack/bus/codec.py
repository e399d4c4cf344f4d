"""A compact binary codec for typed bus messages.

A message is a dataclass whose fields are numpy arrays, floats, ints, bools or strings.
Wire format (little endian): a fixed header `<HQd` (type id, sequence number, monotonic
stamp in seconds), then each field in declaration order:

- ndarray: dtype code (u8), ndim (u8), shape (u32 each), then the raw C-order bytes
- float f64, int i64, bool u8, str u32 length + UTF-8

Arrays decode as read-only views on the received buffer (no copy). Anything that does not
parse, or carries another type id, raises `DecodeError`; the subscriber counts it and moves on.

A string field that carries JSON names its schema in the class's `JSON` table (field -> a type
msgspec validates, such as a Struct or `dict[str, Struct]`; see modpack.bus.reports): a message
whose JSON does not match it (strictly: no "5" for 5, no NaN) is a `DecodeError` too, so what a
consumer reads is well formed. An empty string passes (nothing to report this time).
"""

from __future__ import annotations

import dataclasses
import math
import struct
import typing
import zlib
from typing import Any, Callable, ClassVar

import numpy as np

HEADER = struct.Struct("<HQd")
_U8 = struct.Struct("<B")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_I64 = struct.Struct("<q")

# Only plain numeric dtypes travel; object arrays never do.
_DTYPES = [np.dtype(t) for t in ("float64", "float32", "int64", "int32", "int16", "uint8", "uint16", "uint32", "bool")]
_DTYPE_CODE = {dt: i for i, dt in enumerate(_DTYPES)}


class DecodeError(ValueError):
    """Bytes that are not a well-formed message of the expected type."""


@dataclasses.dataclass
class Message:
    """Base of all bus messages: a sequence number and a monotonic timestamp (s).

    Both are filled in by the publisher when left at their defaults.
    """

    TYPE_ID: ClassVar[int] = 0
    #: True for a type whose messages are large (camera frames): a publisher of it sets up the
    #: shared-memory pool when declared, not on its first message.
    LARGE: ClassVar[bool] = False
    #: string fields that carry JSON -> the schema it must match (see the module docstring)
    JSON: ClassVar[dict[str, Any]] = {}
    seq: int = dataclasses.field(default=0, kw_only=True)
    stamp: float = dataclasses.field(default=0.0, kw_only=True)
    #: who sent it ("<process>@<zenoh session id>"), set by the receiving bus from the sample's
    #: attachment; not part of the encoded message
    source: str = dataclasses.field(default="", kw_only=True, compare=False, repr=False)


_REGISTRY: dict[int, type[Message]] = {}


def message(cls: type[Message]) -> type[Message]:
    """Class decorator: make `cls` a dataclass message and give it a stable type id."""
    cls = dataclasses.dataclass(cls)
    type_id = zlib.crc32(cls.__name__.encode()) & 0xFFFF or 1
    if type_id in _REGISTRY and _REGISTRY[type_id].__name__ != cls.__name__:
        raise TypeError(f"message type id clash between {cls.__name__} and {_REGISTRY[type_id].__name__}")
    cls.TYPE_ID = type_id
    _REGISTRY[type_id] = cls
    _CODECS.pop(cls, None)
    return cls


def _array_encoder(name: str) -> Callable[[Any, list], None]:
    heads: dict = {}  # (dtype, shape) -> the array's header bytes; a stream's arrays rarely change shape

    def enc(value: Any, out: list) -> None:
        arr = value if type(value) is np.ndarray else np.asarray(value)
        if not arr.flags.c_contiguous:
            arr = np.ascontiguousarray(arr)
        key = (arr.dtype, arr.shape)
        head = heads.get(key)
        if head is None:
            if len(heads) >= 64:  # shapes that keep changing: do not grow without bound
                heads.clear()
            code = _DTYPE_CODE.get(arr.dtype)
            if code is None:
                raise TypeError(f"field {name!r}: dtype {arr.dtype} cannot travel on the bus")
            head = heads[key] = bytes((code, arr.ndim)) + _SHAPES[arr.ndim].pack(*arr.shape)
        out.append(head)
        out.append(arr.data)

    return enc


_SHAPES = [struct.Struct(f"<{n}I") for n in range(9)]  # shape headers, by ndim


def _array_decoder(buf: memoryview, pos: int) -> tuple[np.ndarray, int]:
    code, ndim = buf[pos], buf[pos + 1]
    pos += 2
    if code >= len(_DTYPES) or ndim > 8:
        raise DecodeError("bad array header")
    shape = _SHAPES[ndim].unpack_from(buf, pos)
    pos += 4 * ndim
    dtype = _DTYPES[code]
    count = math.prod(shape)
    nbytes = count * dtype.itemsize
    if pos + nbytes > len(buf):
        raise DecodeError("array runs past the end of the message")
    arr = np.frombuffer(buf, dtype=dtype, count=count, offset=pos)
    if ndim != 1:
        arr = arr.reshape(shape)
    return arr, pos + nbytes


def _scalar(st: struct.Struct, cast: Callable) -> tuple[Callable, Callable]:
    def enc(value: Any, out: list) -> None:
        out.append(st.pack(cast(value)))

    def dec(buf: memoryview, pos: int) -> tuple[Any, int]:
        return st.unpack_from(buf, pos)[0], pos + st.size

    return enc, dec


def _str_codec() -> tuple[Callable, Callable]:
    def enc(value: Any, out: list) -> None:
        raw = str(value).encode()
        out.append(_U32.pack(len(raw)))
        out.append(raw)

    def dec(buf: memoryview, pos: int) -> tuple[str, int]:
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + n > len(buf):
            raise DecodeError("string runs past the end of the message")
        return bytes(buf[pos : pos + n]).decode(), pos + n

    return enc, dec


class _Codec:
    def __init__(self, cls: type[Message]):
        hints = typing.get_type_hints(cls)
        self.cls = cls
        self.names: list[str] = []
        self.encoders: list[Callable] = []
        self.decoders: list[Callable] = []
        self._plans: dict[int, tuple] = {}  # message length -> layout (see _remember)
        for f in dataclasses.fields(cls):
            if f.name in ("seq", "stamp", "source"):
                continue
            hint = hints[f.name]
            if hint is np.ndarray:
                enc, dec = _array_encoder(f.name), _array_decoder
            elif hint is float:
                enc, dec = _scalar(_F64, float)
            elif hint is bool:
                enc, dec = _scalar(_U8, bool)
                dec = (lambda d: (lambda b, p: (bool(d(b, p)[0]), p + 1)))(dec)
            elif hint is int:
                enc, dec = _scalar(_I64, int)
            elif hint is str:
                enc, dec = _str_codec()
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: type {hint} cannot travel on the bus")
            self.names.append(f.name)
            self.encoders.append(enc)
            self.decoders.append(dec)
        self.arrays_only = all(d is _array_decoder for d in self.decoders)
        self.json_checks = []
        if cls.JSON:
            import msgspec

            for name, schema in cls.JSON.items():
                if hints.get(name) is not str:
                    raise TypeError(f"{cls.__name__}.{name}: a JSON field must be a str")
                self.json_checks.append((name, msgspec.json.Decoder(schema)))

    def encode(self, msg: Message) -> list:
        out: list = [HEADER.pack(self.cls.TYPE_ID, msg.seq, msg.stamp)]
        for name, enc in zip(self.names, self.encoders):
            enc(getattr(msg, name), out)
        return out

    def decode(self, data: bytes | memoryview) -> Message:
        buf = memoryview(data)
        if len(buf) < HEADER.size:
            raise DecodeError("shorter than a message header")
        type_id, seq, stamp = HEADER.unpack_from(buf, 0)
        if type_id != self.cls.TYPE_ID:
            got = _REGISTRY.get(type_id)
            raise DecodeError(f"expected {self.cls.__name__}, got {got.__name__ if got else f'type id {type_id}'}")
        plan = self._plans.get(len(buf))
        if plan is not None and all(buf[a:b] == head for a, b, head in plan[0]):
            values = {name: np.frombuffer(buf, dtype, count, offset).reshape(shape)
                      for name, offset, dtype, count, shape in plan[1]}
            return self.cls(**values, seq=seq, stamp=stamp)
        pos = HEADER.size
        values = {}
        try:
            for name, dec in zip(self.names, self.decoders):
                values[name], pos = dec(buf, pos)
        except (struct.error, IndexError, UnicodeDecodeError, ValueError) as err:
            raise DecodeError(f"{self.cls.__name__}: {err}") from None
        if pos != len(buf):
            raise DecodeError(f"{self.cls.__name__}: {len(buf) - pos} trailing bytes")
        for name, decoder in self.json_checks:
            if values[name]:
                _check_json(self.cls, name, decoder, values[name])
        if self.arrays_only:
            self._remember(buf, values)
        return self.cls(**values, seq=seq, stamp=stamp)

    def _remember(self, buf: memoryview, values: dict) -> None:
        """A plan for the next message of this length: where each array's header and data sit.
        A message of the same length whose headers match byte for byte has the same layout, so
        it decodes without parsing (only messages of arrays alone get one: a string or a scalar
        changes nothing in the length check but must still be read)."""
        if len(self._plans) >= 16:
            self._plans.clear()
        heads, arrays, pos = [], [], HEADER.size
        for name in self.names:
            arr = values[name]
            head_len = 2 + 4 * arr.ndim
            heads.append((pos, pos + head_len, bytes(buf[pos:pos + head_len])))
            pos += head_len
            arrays.append((name, pos, arr.dtype, arr.size, arr.shape))
            pos += arr.nbytes
        self._plans[len(buf)] = (heads, arrays)


def _check_json(cls: type, name: str, decoder, text: str) -> None:
    import msgspec

    try:
        decoder.decode(text)
    except (msgspec.ValidationError, msgspec.DecodeError) as err:
        raise DecodeError(f"{cls.__name__}.{name}: JSON {err}") from None


_CODECS: dict[type, _Codec] = {}


def _codec(cls: type[Message]) -> _Codec:
    codec = _CODECS.get(cls)
    if codec is None:
        codec = _CODECS[cls] = _Codec(cls)
    return codec


def prepare(cls: type[Message]) -> None:
    """Build the codec of `cls` now (a type that cannot travel fails here, at declaration)."""
    _codec(cls)


def encode_parts(msg: Message) -> list:
    """The message as a list of byte chunks (arrays are not copied)."""
    return _codec(type(msg)).encode(msg)


def header(msg: Message) -> bytes:
    """The header chunk alone (the first of `encode_parts`), from the message's seq and stamp."""
    return HEADER.pack(type(msg).TYPE_ID, msg.seq, msg.stamp)


def encode(msg: Message) -> bytes:
    return b"".join(encode_parts(msg))


def encoded_size(parts: list) -> int:
    return sum(len(p) if isinstance(p, bytes) else p.nbytes for p in parts)


def decode(cls: type[Message], data: bytes | memoryview) -> Message:
    return _codec(cls).decode(data)
