"""Messages: msgpack maps any client reads, arrays as dtype + shape + bytes, bad input names its field."""

from __future__ import annotations

import math

import msgpack
import msgspec
import numpy as np
import pytest

from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import SCHEMA_VERSION, Array, ErrorReply, decode, encode, finite_array
from edgetrace.shared.rig_messages import N_TAXELS, Pose, TapReply, TapRequest


@pytest.mark.parametrize("dtype", ["float64", "float32", "uint8", "uint16", "int32", "int64", "bool"])
def test_array_round_trip_keeps_dtype_shape_and_values(dtype: str) -> None:
    values = (np.arange(24).reshape(2, 3, 4) % 2).astype(dtype)
    arr = Array.of(values)
    out = msgspec.msgpack.decode(msgspec.msgpack.encode(arr), type=Array).numpy()
    assert out.dtype == np.dtype(dtype) and out.shape == (2, 3, 4)
    np.testing.assert_array_equal(out, values)


def test_message_round_trip() -> None:
    req = TapRequest(pose=Pose(x_mm=1.5, y_mm=-2.0, theta_rad=0.25), depth_mm=4.0)
    assert decode(encode(req), TapRequest) == req


def test_any_msgpack_client_reads_a_message() -> None:
    taxels = np.linspace(-1, 1, N_TAXELS)
    wire = encode(ErrorReply(code="not_found", message="no model", field="name"))
    plain = msgpack.unpackb(wire)
    assert plain == {"v": SCHEMA_VERSION, "code": "not_found", "message": "no model", "field": "name"}
    arr = msgpack.unpackb(msgspec.msgpack.encode(Array.of(taxels)))
    assert arr["dtype"] == "float64" and arr["shape"] == [N_TAXELS]
    np.testing.assert_array_equal(np.frombuffer(arr["data"], dtype="<f8"), taxels)


def _raw(doc: object) -> bytes:
    return msgpack.packb(doc)


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        (_raw({"pose": {"x_mm": "a", "y_mm": 1.0}}), "pose.x_mm", "Expected `float`"),
        (_raw({"pose": {"x_mm": math.nan, "y_mm": 1.0}}), "pose.x_mm", "must be finite"),
        (_raw({"pose": {"x_mm": 1.0, "y_mm": 1.0}, "depth_mm": 50.0}), "depth_mm", "must be in (0, 10]"),
        (_raw({"depth_mm": 1.0}), "pose", "missing required field"),
        (_raw({"v": 2, "pose": {"x_mm": 1.0, "y_mm": 1.0}}), "v", "schema version"),
    ],
)
def test_bad_messages_name_the_field_and_the_problem(data: bytes, field: str, words: str) -> None:
    with pytest.raises(MessageError) as info:
        decode(data, TapRequest)
    assert info.value.field == field
    assert words in info.value.message
    assert info.value.code == "bad_message"


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x92\x01\x02", _raw([1, 2])])
def test_garbage_is_a_message_error(data: bytes) -> None:
    with pytest.raises(MessageError, match="TapReply"):
        decode(data, TapReply)


def test_array_bytes_must_match_its_shape() -> None:
    doc = {"dtype": "float64", "shape": [3], "data": b"\x00" * 16}
    with pytest.raises(msgspec.ValidationError, match="must hold 24 bytes"):
        msgspec.msgpack.decode(_raw(doc), type=Array)
    with pytest.raises(msgspec.ValidationError, match="dtype must be one of"):
        msgspec.msgpack.decode(_raw({**doc, "dtype": "object", "data": b""}), type=Array)


def test_finite_array_checks_shape_and_values() -> None:
    np.testing.assert_array_equal(finite_array(Array.of(np.ones(4)), "x", shape=(None,)), np.ones(4))
    with pytest.raises(ValueError, match=r"taxels must have shape 254; got \[253\]"):
        finite_array(Array.of(np.zeros(253)), "taxels", shape=(N_TAXELS,))
    bad = np.zeros(5)
    bad[3] = np.inf
    with pytest.raises(ValueError, match=r"x must be finite; got inf at index \[3\]"):
        finite_array(Array.of(bad), "x")
