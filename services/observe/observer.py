"""The observer: a bus client that follows a rig's run events and camera frames and logs them to
Foxglove channels, served live over the Foxglove WebSocket protocol and/or recorded to one MCAP file
per run (services/observe/topics.py lists what goes where)."""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import foxglove
import numpy as np
from foxglove.channels import CompressedImageChannel, RawImageChannel, SceneUpdateChannel
from foxglove.messages import CompressedImage, RawImage, SceneUpdate, Timestamp

from edgetrace.services.observe import scene
from edgetrace.services.observe.topics import (
    FRAME_INFO,
    IMAGE,
    METADATA,
    PARTS,
    SCENE,
    TAXELS,
    FrameInfo,
    event_topic,
    plain,
    schema_bytes,
)
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import ConfigError, EdgetraceError
from edgetrace.shared.rig_messages import Frame
from edgetrace.shared.run_events import EdgeDone, RunEvent, RunStart, TapDone

log = logging.getLogger(__name__)
FRAME_MAX_BYTES = 16 * 1024 * 1024


@dataclass(frozen=True)
class FrameChoice:
    """Which camera frames go out: those of every ``tap_stride``-th tap seen (1 = every tap), all frames
    of it; as lossless RawImage (``jpeg_quality`` 0) or as JPEG CompressedImage of that quality."""

    tap_stride: int = 1
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        if self.tap_stride < 1:
            raise ConfigError(f"frame tap stride must be >= 1; got {self.tap_stride}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ConfigError("JPEG quality must be 0 (lossless raw frames) or 1-100; "
                              f"got {self.jpeg_quality}")


class Observer:
    """Follows rig ``rig`` on ``bus``. ``port`` (None: no live server) serves ws://``host``:port;
    ``record`` is the MCAP file of the next run, ``record_dir`` a folder for one ``<run id>.mcap`` per run
    (neither: nothing is recorded). Close it (or use it as a context manager)."""

    def __init__(self, bus: Bus, rig: str, *, port: int | None = None, host: str = "127.0.0.1",
                 record: Path | None = None, record_dir: Path | None = None,
                 frames: FrameChoice | None = None) -> None:
        self.rig = keys.check_name(rig, "rig")
        self.record, self.record_dir = record, record_dir
        self.frames = frames or FrameChoice()
        self.context = foxglove.Context()
        self._lock = threading.RLock()
        self._writer: foxglove.MCAPWriter | None = None
        self.recorded: list[Path] = []
        self._closed = False
        self.ended = threading.Condition(self._lock)
        self._reset_run()
        self._channels()
        self.server = None
        if port is not None:
            try:
                self.server = foxglove.start_server(name=f"edgetrace {self.rig}", host=host, port=port,
                                                    context=self.context)
            except RuntimeError as exc:
                raise ConfigError(f"cannot serve the live view on {host}:{port}: {exc}") from exc
            log.info("serving the Foxglove WebSocket protocol on ws://%s:%d", host, self.server.port)
        bus.subscribe(keys.coordinator(self.rig, keys.CoordinatorOp.EVENTS), RunEvent, self.on_event,
                      max_bytes=FRAME_MAX_BYTES)
        bus.subscribe(keys.frames(self.rig), Frame, self.on_frame, max_bytes=FRAME_MAX_BYTES)

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    def _channels(self) -> None:
        ctx = self.context
        image_type = CompressedImageChannel if self.frames.jpeg_quality else RawImageChannel
        self.image = image_type(IMAGE, context=ctx)
        self.scene = SceneUpdateChannel(SCENE, context=ctx)
        self.taxels = SceneUpdateChannel(TAXELS, context=ctx)
        self.frame_info = self._json_channel(FRAME_INFO, FrameInfo)
        self.parts = {kind: self._json_channel(event_topic(kind), part) for kind, part in PARTS.items()}

    def _json_channel(self, topic: str, kind: type) -> foxglove.Channel:
        schema = foxglove.Schema(name=f"edgetrace.{kind.__name__}", encoding="jsonschema",
                                 data=schema_bytes(kind))
        return foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.context)

    def _reset_run(self) -> None:
        self.run_id = ""
        self._taps: list[TapDone] = []
        self._edges: list[EdgeDone] = []
        self._lines = 0
        self._frame_taps: list[int] = []
        self._pins_px: np.ndarray | None = None

    # events ------------------------------------------------------------------------------------------
    def on_event(self, _key: str, event: RunEvent) -> None:
        with self._lock:
            if self._closed:
                return
            if event.start is not None:
                self._begin(event.run_id, event.start)
            elif event.run_id != self.run_id:
                return
            stamp, t_ns = event.stamp_s, int(event.stamp_s * 1e9)
            self.parts[event.kind].log(plain(event.body), log_time=t_ns)
            update = self._draw(event, stamp)
            if update is not None:
                self.scene.log(update, log_time=t_ns)
            if event.tap is not None and self._pins_px is not None:
                self.taxels.log(scene.taxel_field(event.tap, self._pins_px, stamp), log_time=t_ns)
            if event.end is not None:
                self._finish()

    def _draw(self, event: RunEvent, stamp: float) -> SceneUpdate | None:
        if event.start is not None:
            return scene.outline(event.start, stamp)
        if event.tap is not None:
            previous = self._taps[-1] if self._taps else None
            self._taps.append(event.tap)
            return scene.tap(event.tap, previous, stamp)
        if event.edge is not None:
            previous_edge = self._edges[-1] if self._edges else None
            self._edges.append(event.edge)
            return scene.edge(event.edge, len(self._edges) - 1, previous_edge, stamp)
        if event.line is not None:
            self._lines += 1
            return scene.line(event.line, self._lines - 1, stamp)
        return None

    def _begin(self, run_id: str, start: RunStart) -> None:
        """A new run: clear the scene and open its recording."""
        if self._writer is not None:
            log.warning("run %s started before run %s ended; closing its recording", run_id, self.run_id)
            self._finish()
        self._reset_run()
        self.run_id = run_id
        self.scene.log(SceneUpdate(deletions=[foxglove.messages.SceneEntityDeletion(
            type=foxglove.messages.SceneEntityDeletionType.All)]))
        path = self.record if self.record is not None else (
            self.record_dir / f"{run_id}.mcap" if self.record_dir is not None else None)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context)
        self._path = path
        self._writer.write_metadata(METADATA, {
            "run_id": run_id, "rig": start.rig, "model": start.model, "stimulus": json.dumps(start.stimulus),
            "seed": json.dumps(start.seed), "settings": json.dumps(start.settings, sort_keys=True),
            "frames": json.dumps({"tap_stride": self.frames.tap_stride,
                                  "jpeg_quality": self.frames.jpeg_quality})})
        log.info("recording run %s to %s", run_id, path)

    def _finish(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self.recorded.append(self._path)
            log.info("recorded run %s to %s", self.run_id, self._path)
        self.ended.notify_all()

    def wait_recorded(self, count: int, timeout_s: float) -> bool:
        """Wait until ``count`` recordings are closed; False on timeout."""
        with self._lock:
            return self.ended.wait_for(lambda: len(self.recorded) >= count, timeout=timeout_s)

    # frames ------------------------------------------------------------------------------------------
    def on_frame(self, _key: str, frame: Frame) -> None:
        with self._lock:
            if self._closed or not self.run_id:
                return
            if frame.tap_id not in self._frame_taps:
                self._frame_taps.append(frame.tap_id)
            if (len(self._frame_taps) - 1) % self.frames.tap_stride:
                return
            image = frame.image.numpy()
            if self._pins_px is None and frame.index == 0:
                self._pins_px = _neutral_pins(image)
            t_ns = int(frame.stamp_s * 1e9)
            self.frame_info.log(plain(FrameInfo(tap_id=frame.tap_id, index=frame.index, stamp_ns=t_ns)),
                                log_time=t_ns)
            self.image.log(self._image(image, t_ns), log_time=t_ns)  # type: ignore[arg-type]

    def _image(self, image: np.ndarray, t_ns: int) -> RawImage | CompressedImage:
        stamp = Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
        if self.frames.jpeg_quality:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.frames.jpeg_quality])
            assert ok, "OpenCV encodes any uint8 H×W image"
            return CompressedImage(timestamp=stamp, frame_id="camera", data=data.tobytes(), format="jpeg")
        h, w = image.shape
        return RawImage(timestamp=stamp, frame_id="camera", width=w, height=h, encoding="mono8", step=w,
                        data=np.ascontiguousarray(image).tobytes())

    def close(self) -> None:
        """Close the recording (if a run is still going: what it holds so far) and stop the server; the
        bus's subscriptions end with the bus, and are ignored from now on."""
        with self._lock:
            self._closed = True
            if self._writer is not None:
                log.warning("closing the recording of run %s before its end", self.run_id)
                self._finish()
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _neutral_pins(image: np.ndarray) -> np.ndarray | None:
    """The pins of a tap's first frame (out of contact) in the pins service's canonical order, where the
    taxel arrows start; None if the frame shows too few pins."""
    try:
        return TapExtractor(image).neutral_pins
    except EdgetraceError as exc:
        log.info("no taxel field yet: %s", exc)
        return None
