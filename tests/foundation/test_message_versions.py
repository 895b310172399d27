"""The compatibility rule of docs/protocol.md: unknown fields are ignored within a schema version, and a
message of another version is refused with an error naming both versions."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import SCHEMA_VERSION, Array, decode, encode
from edgetrace.shared.model_messages import LineRecord, ModelInfo, PredictRequest
from edgetrace.shared.rig_messages import N_TAXELS, Empty, Pose, TapRequest


def _newer(msg: object, **extra: object) -> bytes:
    """``msg`` as a newer peer of the same version would send it: with fields this side does not know."""
    doc = msgpack.unpackb(encode(msg))  # type: ignore[arg-type]
    return msgpack.packb({**doc, **extra})


def test_an_older_server_decodes_a_request_with_an_extra_optional_field() -> None:
    request = TapRequest(pose=Pose(x_mm=1.0, y_mm=2.0), depth_mm=3.0)
    wire = _newer(request, speed_mm_s=20.0, pose={"v": 1, "x_mm": 1.0, "y_mm": 2.0, "frame": "work"})
    assert decode(wire, TapRequest) == request


def test_extra_fields_inside_arrays_and_nested_records_are_ignored_too() -> None:
    taxels = np.linspace(-1.0, 1.0, N_TAXELS)
    doc = msgpack.unpackb(encode(PredictRequest(taxels=Array.of(taxels))))
    doc["taxels"]["order"] = "C"
    got = decode(msgpack.packb(doc), PredictRequest)
    np.testing.assert_array_equal(got.taxels.numpy(), taxels)
    info = ModelInfo(name="m", n_taps=2, n_lines=1, sigma_f=1.0, l_r_mm=2.0, l_phi=1.0, sigma_n=1.0,
                     revision=2, created_s=0.0, updated_s=1.0,
                     lines=[LineRecord(phi=0.1, edge_mm=0.0, bracketed=True, taps=1, added_s=1.0)])
    doc = msgpack.unpackb(encode(info))
    doc["lines"][0]["source"] = "rig-b"
    assert decode(msgpack.packb(doc), ModelInfo) == info


def test_a_message_without_v_is_the_current_version() -> None:
    assert decode(msgpack.packb({}), Empty) == Empty()
    assert decode(msgpack.packb({"x_mm": 1.0, "y_mm": 2.0}), Pose).v == SCHEMA_VERSION


@pytest.mark.parametrize(
    "doc",
    [
        {"v": 2, "pose": {"x_mm": 1.0, "y_mm": 2.0}},
        {"v": 2, "pose": {"x_mm": 1.0, "y_mm": 2.0}, "depth_mm": 50.0},
        {"v": 2, "target": [1.0, 2.0]},
    ],
    ids=["valid-fields", "invalid-field", "reshaped-message"],
)
def test_a_message_of_version_2_is_refused_naming_both_versions(doc: dict[str, object]) -> None:
    """Whatever else is wrong with it, a v=2 message is reported as a version mismatch (its fields may
    mean something else in version 2)."""
    with pytest.raises(MessageError) as info:
        decode(msgpack.packb(doc), TapRequest)
    assert info.value.field == "v" and info.value.code == "bad_message"
    assert "schema version 2" in info.value.message and "version 1 only" in info.value.message


def test_a_nested_message_of_another_version_is_refused_at_its_path() -> None:
    with pytest.raises(MessageError) as info:
        decode(msgpack.packb({"pose": {"v": 3, "x_mm": 1.0, "y_mm": 2.0}}), TapRequest)
    assert info.value.field == "pose.v" and "schema version 3" in info.value.message


def test_a_non_integer_version_is_refused() -> None:
    with pytest.raises(MessageError) as info:
        decode(msgpack.packb({"v": "1"}), Empty)
    assert info.value.field == "v" and "'1'" in info.value.message
