"""Mutated copies of a valid message, drawn from a seeded generator: what a buggy or hostile client sends.

Each mutation works on the msgpack bytes or on the decoded map (bytes kept as bytes) and re-encodes it:
bit flips, truncations, a field of the wrong type, NaN/inf in a number or an array, absurd array shapes,
an extra or a missing field, a wrong schema version ``v``, random bytes, and a non-map root. Whether the
result is still a valid request is for the caller to decide (``edgetrace.shared.messages.decode``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

Path = tuple[Any, ...]   # keys (str) and list indices (int) from the root map to one value
_ARRAY_KEYS = {"dtype", "shape", "data"}
_FLOAT_DTYPES = {"float64": "<d", "float32": "<f"}


@dataclass(frozen=True)
class Mutant:
    """One mutated payload and how it was made (``kind``: the mutation; ``detail``: where)."""

    kind: str
    detail: str
    payload: bytes


def _leaves(value: Any, path: Path = ()) -> list[Path]:
    """Every path to a value inside ``value``, the containers themselves included (not the root)."""
    found: list[Path] = [path] if path else []
    if isinstance(value, dict):
        for k, v in value.items():
            found += _leaves(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            found += _leaves(v, (*path, i))
    return found


def _arrays(value: Any, path: Path = ()) -> list[Path]:
    """Paths of every embedded Array map (dtype, shape, data)."""
    if isinstance(value, dict):
        if set(value) >= _ARRAY_KEYS:
            return [path]
        return [p for k, v in value.items() for p in _arrays(v, (*path, k))]
    return []


def _get(doc: Any, path: Path) -> Any:
    for step in path:
        doc = doc[step]
    return doc


def _set(doc: Any, path: Path, value: Any) -> None:
    _get(doc, path[:-1])[path[-1]] = value


def _name(path: Path) -> str:
    return ".".join(str(p) for p in path) or "(root)"


class Mutator:
    """Draws mutants of one valid message; the same seed and message give the same mutants."""

    def __init__(self, valid: bytes, seed: int) -> None:
        self.valid = valid
        self.doc = msgspec.msgpack.decode(valid)
        self.rng = np.random.default_rng(seed)
        self.kinds: dict[str, Callable[[], Mutant]] = {
            "bit_flip": self.bit_flip, "truncate": self.truncate, "wrong_type": self.wrong_type,
            "non_finite": self.non_finite, "huge_shape": self.huge_shape, "extra_field": self.extra_field,
            "missing_field": self.missing_field, "wrong_v": self.wrong_v, "garbage": self.garbage,
            "non_map": self.non_map,
        }

    def draw(self) -> Mutant:
        """One mutant of a kind chosen uniformly."""
        names = list(self.kinds)
        return self.kinds[names[int(self.rng.integers(len(names)))]]()

    def _copy(self) -> Any:
        return msgspec.msgpack.decode(self.valid)

    def _pick(self, paths: list[Path]) -> Path | None:
        return paths[int(self.rng.integers(len(paths)))] if paths else None

    def bit_flip(self) -> Mutant:
        data = bytearray(self.valid)
        spots = []
        for _ in range(int(self.rng.integers(1, 4))):
            at, bit = int(self.rng.integers(len(data))), int(self.rng.integers(8))
            data[at] ^= 1 << bit
            spots.append(f"{at}:{bit}")
        return Mutant("bit_flip", "byte:bit " + " ".join(spots), bytes(data))

    def truncate(self) -> Mutant:
        cut = int(self.rng.integers(len(self.valid)))
        return Mutant("truncate", f"{cut} of {len(self.valid)} bytes", self.valid[:cut])

    def wrong_type(self) -> Mutant:
        doc = self._copy()
        path = self._pick(_leaves(doc))
        choices: list[Any] = ["text", -7, 3.5, True, None, [1, 2], {"a": 1}, b"\x00\x01", 2**63 - 1]
        value = choices[int(self.rng.integers(len(choices)))]
        if path is None:
            return Mutant("wrong_type", "root", msgspec.msgpack.encode(value))
        _set(doc, path, value)
        return Mutant("wrong_type", f"{_name(path)} = {value!r}", msgspec.msgpack.encode(doc))

    def non_finite(self) -> Mutant:
        doc = self._copy()
        value = (math.nan, math.inf, -math.inf)[int(self.rng.integers(3))]
        arrays = [p for p in _arrays(doc) if _get(doc, p).get("dtype") in _FLOAT_DTYPES
                  and len(_get(doc, p).get("data", b"")) > 0]
        floats = [p for p in _leaves(doc) if isinstance(_get(doc, p), float)]
        if arrays and (not floats or self.rng.random() < 0.5):
            path = self._pick(arrays)
            assert path is not None
            arr = _get(doc, path)
            fmt = _FLOAT_DTYPES[arr["dtype"]]
            size = struct.calcsize(fmt)
            at = int(self.rng.integers(len(arr["data"]) // size)) * size
            arr["data"] = arr["data"][:at] + struct.pack(fmt, value) + arr["data"][at + size:]
            return Mutant("non_finite", f"{_name(path)}[{at // size}] = {value}", msgspec.msgpack.encode(doc))
        path = self._pick(floats) or self._pick(_leaves(doc))
        if path is None:
            return Mutant("non_finite", "root", msgspec.msgpack.encode(value))
        _set(doc, path, value)
        return Mutant("non_finite", f"{_name(path)} = {value}", msgspec.msgpack.encode(doc))

    def huge_shape(self) -> Mutant:
        doc = self._copy()
        path = self._pick(_arrays(doc))
        shapes: list[list[int]] = [[2**31, 2**31], [10**9], [-1, 254], [2**62, 2**62, 2**62], [0],
                                   [1, 0, 254], [3, 10**8]]
        shape = shapes[int(self.rng.integers(len(shapes)))]
        if path is None:
            doc["shape"] = shape
            return Mutant("huge_shape", f"shape = {shape} (no array here)", msgspec.msgpack.encode(doc))
        _get(doc, path)["shape"] = shape
        return Mutant("huge_shape", f"{_name(path)}.shape = {shape}", msgspec.msgpack.encode(doc))

    def extra_field(self) -> Mutant:
        doc = self._copy()
        maps = [(), *[p for p in _leaves(doc) if isinstance(_get(doc, p), dict)]]
        path = maps[int(self.rng.integers(len(maps)))]
        name = f"x{int(self.rng.integers(1000))}"
        _get(doc, path)[name] = "x" * int(self.rng.integers(0, 64))
        return Mutant("extra_field", f"{_name((*path, name))}", msgspec.msgpack.encode(doc))

    def missing_field(self) -> Mutant:
        doc = self._copy()
        keyed = [p for p in _leaves(doc) if isinstance(p[-1], str)]
        path = self._pick(keyed)
        if path is None:
            return Mutant("missing_field", "nothing to remove", msgspec.msgpack.encode(doc))
        del _get(doc, path[:-1])[path[-1]]
        return Mutant("missing_field", _name(path), msgspec.msgpack.encode(doc))

    def wrong_v(self) -> Mutant:
        doc = self._copy()
        choices: list[Any] = [0, 2, -1, 99, "1", None, 2**40, 1.5]
        doc["v"] = choices[int(self.rng.integers(len(choices)))]
        return Mutant("wrong_v", f"v = {doc['v']!r}", msgspec.msgpack.encode(doc))

    def garbage(self) -> Mutant:
        size = int(self.rng.integers(1, 256))
        return Mutant("garbage", f"{size} random bytes", self.rng.bytes(size))

    def non_map(self) -> Mutant:
        roots: list[Any] = [[self.doc], 1, "edgetrace", None, [], b"\x80"]
        root = roots[int(self.rng.integers(len(roots)))]
        return Mutant("non_map", f"root = {type(root).__name__}", msgspec.msgpack.encode(root))
