"""Typed message schemas, encoded as msgpack maps that any msgpack client can read.

Every message is a ``Message`` (a msgspec Struct) with a schema version ``v``; arrays travel as
``Array`` = dtype + shape + raw little-endian bytes. ``decode`` validates types, shapes and finiteness
at the boundary and raises MessageError naming the offending field, so code inside can trust its inputs.

Compatibility (docs/protocol.md, "Versions"): within one schema version fields are only ever added, as
optional ones, so unknown fields are ignored (a newer peer's extra field does not break an older one);
a message of another version ``v`` is refused with an error naming both versions.

Sizes are bounded before anything is allocated: ``check_size`` (used by the bus on every query, and by
``decode`` when given ``max_bytes``) refuses a payload longer than its limit from its length alone, and
``finite_array(max_rows=...)`` caps the rows of an array inside a message.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, TypeVar

import msgspec
import numpy as np

from edgetrace.shared.errors import MessageError

SCHEMA_VERSION = 1
_DTYPES = ("float64", "float32", "uint8", "uint16", "int32", "int64", "bool")
_PATH = re.compile(r" - at `\$\.?(?P<path>[^`]*)`$")
_UNKNOWN = re.compile(r"(?:unknown|missing required) field `(?P<name>[^`]+)`")
_NAMED = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*) must\b")

M = TypeVar("M", bound="Message")
Version = Annotated[int, msgspec.Meta(
    description="schema version; a message of another version is refused (docs/protocol.md, Versions)",
    extra_json_schema={"const": SCHEMA_VERSION})]


def version_problem(v: object) -> str:
    """The refusal of a message of schema version ``v``, naming both versions."""
    return (f"v must be {SCHEMA_VERSION}: the message is schema version {v!r}, this side speaks version "
            f"{SCHEMA_VERSION} only")


class Message(msgspec.Struct, kw_only=True):
    """Base of every message: a msgpack map with a schema version; unknown fields are ignored."""

    v: Version = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.v != SCHEMA_VERSION:
            raise ValueError(version_problem(self.v))


class _Versioned(msgspec.Struct):
    """Just the ``v`` of a message, read when a decode fails (a newer version explains the failure)."""

    v: Any = SCHEMA_VERSION


class Array(msgspec.Struct):
    """A numpy array on the wire: dtype name, shape, C-order little-endian bytes."""

    dtype: str
    shape: list[int]
    data: bytes

    def __post_init__(self) -> None:
        if self.dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {list(_DTYPES)}; got {self.dtype!r}")
        if any(d < 0 for d in self.shape):
            raise ValueError(f"shape must be non-negative; got {self.shape}")
        expected = math.prod(self.shape) * np.dtype(self.dtype).itemsize
        if len(self.data) != expected:
            raise ValueError(
                f"data must hold {expected} bytes for shape {self.shape} of {self.dtype}; "
                f"got {len(self.data)}"
            )

    @classmethod
    def of(cls, array: Any, dtype: str | None = None) -> Array:
        arr = np.asarray(array, dtype=dtype)
        arr = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
        return cls(dtype=arr.dtype.name, shape=list(arr.shape), data=arr.tobytes())

    def numpy(self) -> np.ndarray:
        """A read-only view of the bytes as an array."""
        return np.frombuffer(self.data, dtype=np.dtype(self.dtype).newbyteorder("<")).reshape(self.shape)


class ErrorReply(Message):
    """What a service replies instead of a result: a stable code, a message, and the field concerned."""

    code: str
    message: str
    field: str | None = None


def finite_array(arr: Array, name: str, *, shape: tuple[int | None, ...] | None = None,
                 max_rows: int | None = None) -> np.ndarray:
    """Return ``arr`` as float64, checking its shape (None = any length), at most ``max_rows`` rows
    (checked on the shape, before any conversion), and that every value is finite."""
    if max_rows is not None and arr.shape and arr.shape[0] > max_rows:
        raise ValueError(f"{name} must have at most {max_rows} rows; got {arr.shape[0]}")
    values = arr.numpy()
    if values.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be numeric; got dtype {values.dtype}")
    if shape is not None and (
        values.ndim != len(shape)
        or any(s is not None and s != d for s, d in zip(shape, values.shape, strict=True))
    ):
        want = "×".join("N" if s is None else str(s) for s in shape)
        raise ValueError(f"{name} must have shape {want}; got {list(values.shape)}")
    values = values.astype(np.float64)
    if not np.all(np.isfinite(values)):
        bad = np.argwhere(~np.isfinite(values))[0].tolist()
        raise ValueError(f"{name} must be finite; got {values[tuple(bad)]} at index {bad}")
    return values


def check_finite(**values: float) -> None:
    """Raise ValueError naming the first non-finite scalar (used in __post_init__ of messages)."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite; got {value}")


_encoder = msgspec.msgpack.Encoder()


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


def check_size(size: int, max_bytes: int, what: str) -> None:
    """Raise MessageError (field ``payload``) if a payload of ``size`` bytes exceeds ``max_bytes``; called
    on the length alone, so an oversized request is refused before it is copied or decoded."""
    if size > max_bytes:
        raise MessageError(f"{what} payload is {size} bytes; the limit is {max_bytes} bytes "
                           f"({max_bytes / 1024:.0f} KiB)", field="payload")


def decode(data: bytes | bytearray | memoryview, kind: type[M], *, max_bytes: int | None = None) -> M:
    """Decode and validate ``data`` as ``kind`` (at most ``max_bytes`` long when given, checked first);
    raise MessageError naming the field and the problem."""
    if max_bytes is not None:
        check_size(len(data), max_bytes, kind.__name__)
    try:
        return msgspec.msgpack.decode(bytes(data), type=kind)
    except msgspec.ValidationError as exc:
        version = _version_of(data)
        if version != SCHEMA_VERSION:
            raise MessageError(f"invalid {kind.__name__}: {version_problem(version)}", field="v") from exc
        problem, field = _locate(str(exc))
        raise MessageError(f"invalid {kind.__name__}: {problem}", field=field) from exc
    except msgspec.DecodeError as exc:
        raise MessageError(f"{kind.__name__} is not valid msgpack: {exc}") from exc


def _version_of(data: bytes | bytearray | memoryview) -> object:
    """The top-level ``v`` of a msgpack map (the current version if absent or unreadable)."""
    try:
        return msgspec.msgpack.decode(bytes(data), type=_Versioned).v
    except msgspec.MsgspecError:
        return SCHEMA_VERSION


def _locate(text: str) -> tuple[str, str | None]:
    """Split msgspec's error text into (problem, dotted field path); an unknown or missing field, or a
    ``__post_init__`` message of the form "<field> must ..." names the field itself."""
    match = _PATH.search(text)
    path = match.group("path") if match else ""
    problem = _PATH.sub("", text)
    named = _UNKNOWN.search(problem) or _NAMED.match(problem)
    if named:
        path = f"{path}.{named.group('name')}" if path else named.group("name")
    return problem, path or None
