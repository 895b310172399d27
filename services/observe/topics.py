"""The topics an observer serves and records, and the JSON form of the run's events on them.

Standard Foxglove schemas where one fits: ``/camera/image`` (foxglove.RawImage, mono8, the camera frame),
``/scene/work`` (foxglove.SceneUpdate in frame ``work``, metres: outline, taps, moves, lines, edges, the
sensor) and ``/scene/taxels`` (foxglove.SceneUpdate in frame ``tactip``: each pin's displacement as an
arrow, pixels/1000). The rest are JSON with a JSON Schema named ``edgetrace.<part>``: one topic per part of
shared/run_events.py's RunEvent (``/run/start`` … ``/run/end``) whose fields are the part's, arrays as
nested lists; and ``/camera/frame_info`` (which tap and frame each image is).
"""

from __future__ import annotations

import json
from typing import Any

import msgspec
import numpy as np

from edgetrace.shared.messages import Array
from edgetrace.shared.run_events import (
    EdgeDone,
    LineDone,
    PhaseDone,
    PredictionDone,
    RunEnd,
    RunStart,
    TapDone,
)

IMAGE = "/camera/image"
FRAME_INFO = "/camera/frame_info"
SCENE = "/scene/work"
TAXELS = "/scene/taxels"
WORK_FRAME = "work"
TACTIP_FRAME = "tactip"
METADATA = "edgetrace.run"
"""Name of the MCAP metadata record holding the run's settings (values are JSON text)."""

PARTS: dict[str, type[msgspec.Struct]] = {
    "start": RunStart, "tap": TapDone, "prediction": PredictionDone, "line": LineDone, "edge": EdgeDone,
    "phase": PhaseDone, "end": RunEnd,
}


class FrameInfo(msgspec.Struct, kw_only=True):
    """Which tap and frame the image logged with the same ``stamp_ns`` is (its RawImage timestamp)."""

    tap_id: int
    index: int
    stamp_ns: int


def event_topic(kind: str) -> str:
    return f"/run/{kind}"


def _plain(value: Any) -> Any:
    if isinstance(value, Array):
        return value.numpy().tolist()
    if isinstance(value, msgspec.Struct):
        return {f: _plain(getattr(value, f)) for f in value.__struct_fields__ if f != "v"}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def plain(part: msgspec.Struct) -> dict[str, Any]:
    """``part`` as the JSON object its topic carries: arrays become nested lists, no ``v`` fields."""
    result = _plain(part)
    assert isinstance(result, dict)
    return result


def _without_arrays(node: Any) -> Any:
    if isinstance(node, dict):
        if node.get("$ref") == "#/$defs/Array":
            return {"type": "array", "description": "numbers as nested lists, row-major"}
        return {k: _without_arrays(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_without_arrays(v) for v in node]
    return node


def json_schema(kind: type[msgspec.Struct]) -> dict[str, Any]:
    """The JSON Schema of ``kind`` as ``plain`` writes it (msgspec's, with arrays as nested lists and
    no schema-version field)."""
    schema = _without_arrays(msgspec.json.schema(kind))
    defs = schema.get("$defs", {})
    defs.pop("Array", None)
    for definition in defs.values():
        props = definition.get("properties", {})
        props.pop("v", None)
    return schema


def schema_bytes(kind: type[msgspec.Struct]) -> bytes:
    return json.dumps(json_schema(kind), sort_keys=True).encode()
