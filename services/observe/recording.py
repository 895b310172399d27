"""A run read back from its MCAP recording with the ``mcap`` reader alone: the run's events (as the
shared/run_events.py parts), its settings, and the camera frames of each tap; ``to_record`` rebuilds the
RunRecord they came from, so a recording can be plotted and scored like a run folder."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import msgspec
import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from edgetrace.services.coordinator.record import CollectedLine, EdgeRecord, RunRecord, TapRecord
from edgetrace.services.observe import protowire
from edgetrace.services.observe.topics import FRAME_INFO, IMAGE, METADATA, PARTS, FrameInfo, event_topic
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.run_events import (
    EdgeDone,
    LineDone,
    PhaseDone,
    PredictionDone,
    RunEnd,
    RunStart,
    TapDone,
)

_TOPICS = {event_topic(kind): kind for kind in PARTS}


@dataclass
class Recording:
    """Everything one MCAP file holds of a run; ``frames[tap_id]`` are its frames in order."""

    path: Path
    metadata: dict[str, str]
    start: RunStart
    taps: list[TapDone] = field(default_factory=list)
    predictions: dict[int, PredictionDone] = field(default_factory=dict)
    lines: list[LineDone] = field(default_factory=list)
    edges: list[EdgeDone] = field(default_factory=list)
    phases: list[PhaseDone] = field(default_factory=list)
    end: RunEnd | None = None
    frames: dict[int, list[np.ndarray]] = field(default_factory=dict)
    order: list[tuple[str, int]] = field(default_factory=list)
    """(kind, position in its list) of every event part in log order; for a prediction, its tap's index."""

    @property
    def settings(self) -> dict[str, Any]:
        return dict(json.loads(self.metadata.get("settings", "{}")))

    def outline_mm(self) -> np.ndarray | None:
        return None if self.start.outline_mm is None else self.start.outline_mm.numpy().astype(float)

    def to_record(self) -> RunRecord:
        """The run record the events were made from (taxels, poses, predictions, lines, edges, the end)."""
        rec = RunRecord(settings=self.settings, seed=self.start.seed, stimulus=self.start.stimulus,
                        rig=self.start.rig, model=self.start.model,
                        start=(self.start.start.x_mm, self.start.start.y_mm, self.start.start.theta_rad))
        for t in self.taps:
            p = self.predictions.get(t.index)
            rec.taps.append(TapRecord(
                index=t.index, tap_id=t.tap_id, phase=t.phase, step=t.step,
                commanded=(t.commanded.x_mm, t.commanded.y_mm, t.commanded.theta_rad),
                reached=(t.reached.x_mm, t.reached.y_mm, t.reached.theta_rad),
                taxels=t.taxels.numpy().astype(float), pins_found=t.pins_found, started_s=t.started_s,
                ended_s=t.ended_s, r_mm=p.r_mm if p else None, phi=p.phi if p else None,
                r_sd_mm=p.r_sd_mm if p else None, revision=p.revision if p else None))
        rec.lines = [CollectedLine(step=ln.step, phase=ln.phase, taps=list(ln.taps),
                                   centre=(ln.centre_mm[0], ln.centre_mm[1]),
                                   direction=(ln.direction[0], ln.direction[1]),
                                   positions_mm=list(ln.positions_mm), edge_mm=ln.edge_mm, phi=ln.phi,
                                   bracketed=ln.bracketed, added=ln.added, revision=ln.revision,
                                   contact=ln.contact, labels=ln.labels) for ln in self.lines]
        rec.edges = [EdgeRecord(step=e.step, x_mm=e.x_mm, y_mm=e.y_mm, source=e.source) for e in self.edges]
        if self.end is not None:
            rec.completed, rec.reason, rec.steps = self.end.completed, self.end.reason, self.end.steps
        if self.taps:
            rec.started_s, rec.ended_s = self.taps[0].started_s, self.taps[-1].ended_s
        return rec


def read(path: str | Path) -> Recording:
    """Read ``path``; a file that is not an edgetrace recording raises ConfigError saying what is wrong."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return _read(path, f)
    except FileNotFoundError:
        raise ConfigError(f"no recording at {path}") from None
    except (OSError, McapError, msgspec.ValidationError, ValueError, KeyError) as exc:
        raise ConfigError(f"{path} is not a readable edgetrace recording: {exc}") from exc


def _read(path: Path, f: Any) -> Recording:
    reader = make_reader(f)
    metadata: dict[str, str] = {}
    for record in reader.iter_metadata():
        if record.name == METADATA:
            metadata = dict(record.metadata)
    parts: dict[str, list[Any]] = {kind: [] for kind in PARTS}
    infos: dict[int, FrameInfo] = {}
    images: list[tuple[int, np.ndarray]] = []
    order: list[tuple[str, int]] = []
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        topic = channel.topic
        if topic in _TOPICS:
            kind = _TOPICS[topic]
            part = msgspec.convert(_arrays(json.loads(message.data)), PARTS[kind])
            parts[kind].append(part)
            at = part.index if isinstance(part, PredictionDone) else len(parts[kind]) - 1
            order.append((kind, at))
        elif topic == FRAME_INFO:
            info = msgspec.convert(json.loads(message.data), FrameInfo)
            infos[info.stamp_ns] = info
        elif topic == IMAGE:
            images.append(_image(schema.name if schema else "", message.data))
    if len(parts["start"]) != 1:
        raise ValueError(f"a recording holds one run: found {len(parts['start'])} run starts")
    rec = Recording(path=path, metadata=metadata, start=parts["start"][0], taps=parts["tap"],
                    predictions={p.index: p for p in parts["prediction"]}, lines=parts["line"],
                    edges=parts["edge"], phases=parts["phase"], end=(parts["end"] or [None])[-1], order=order)
    for stamp_ns, image in images:
        if stamp_ns not in infos:
            raise ValueError(f"an image at {stamp_ns} ns has no {FRAME_INFO} message")
        rec.frames.setdefault(infos[stamp_ns].tap_id, []).append(image)
    return rec


_ARRAY_FIELDS = {"taxels", "outline_mm"}


def _arrays(doc: dict[str, Any]) -> dict[str, Any]:
    """The nested lists of array fields back in the shared Array form msgspec converts."""
    from edgetrace.shared.messages import Array

    out = dict(doc)
    for name in _ARRAY_FIELDS & set(out):
        if out[name] is not None:
            arr = Array.of(np.asarray(out[name], dtype=float))
            out[name] = {"dtype": arr.dtype, "shape": arr.shape, "data": arr.data}
    return out


def _image(schema: str, data: bytes) -> tuple[int, np.ndarray]:
    """(timestamp ns, grey image) of a foxglove.RawImage (mono8) or CompressedImage message."""
    fields = protowire.fields(data)
    stamp = protowire.timestamp_ns(fields.get(1, b""))
    if schema == "foxglove.RawImage":
        w, h = int(fields.get(2, 0)), int(fields.get(3, 0))
        encoding = bytes(fields.get(4, b"")).decode()
        if encoding != "mono8":
            raise ValueError(f"raw images must be mono8; got {encoding!r}")
        step = int(fields.get(5, w))
        buf = np.frombuffer(bytes(fields.get(6, b"")), dtype=np.uint8)
        return stamp, buf.reshape(h, step)[:, :w].copy()
    if schema == "foxglove.CompressedImage":
        image = cv2.imdecode(np.frombuffer(bytes(fields.get(2, b"")), dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise ValueError("a compressed image does not decode")
        return stamp, image
    raise ValueError(f"{IMAGE} carries {schema!r}, not a foxglove image")
