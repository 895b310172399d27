"""Just enough of the protobuf wire format to read Foxglove's image messages back from a recording
(field numbers from the schemas foxglove-sdk writes), so reading needs no protobuf runtime."""

from __future__ import annotations

import struct

Value = int | bytes


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if at >= len(data):
            raise ValueError("protobuf message ends inside a varint")
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, at
        shift += 7


def fields(data: bytes) -> dict[int, Value]:
    """Field number → value of a message's top-level fields (the last one wins if repeated): varints and
    fixed-width fields as ints, length-delimited ones as bytes."""
    data = bytes(data)
    out: dict[int, Value] = {}
    at = 0
    while at < len(data):
        key, at = _varint(data, at)
        number, wire = key >> 3, key & 7
        if wire == 0:
            out[number], at = _varint(data, at)
        elif wire == 1:
            out[number] = struct.unpack_from("<Q", data, at)[0]
            at += 8
        elif wire == 2:
            size, at = _varint(data, at)
            if at + size > len(data):
                raise ValueError(f"protobuf field {number} runs past the message's end")
            out[number] = data[at:at + size]
            at += size
        elif wire == 5:
            out[number] = struct.unpack_from("<I", data, at)[0]
            at += 4
        else:
            raise ValueError(f"protobuf wire type {wire} (field {number}) is not supported")
    return out


def timestamp_ns(data: Value) -> int:
    """A google.protobuf.Timestamp message (seconds = 1, nanos = 2) in nanoseconds."""
    parts = fields(data) if isinstance(data, bytes) else {}
    return int(parts.get(1, 0)) * 1_000_000_000 + int(parts.get(2, 0))
