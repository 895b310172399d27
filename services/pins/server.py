"""The pins service: frames from the configured source and tap events from the arm in, per-tap taxels out.

    keys.tap_taxels(rig, "*")  TaxelsRequest → TapTaxels   waits (bounded) for that tap to complete
    keys.neutral(rig)          Empty → NeutralReply         recaptures the neutral frame

A taxels request waits on threads of its own (settings.TAXELS_POOL at once, a further one is refused as
busy) for at most ``max_wait_s`` (settings.MAX_WAIT_S) whatever its ``timeout_s``, so stray waits cannot
starve a real tap's request. The neutral is recaptured only on an explicit request to its exact key.

With its own camera (source usb or replay) and EDGETRACE_PINS_PUBLISH_FRAMES=1 it republishes every
frame of a tap on keys.frames(rig), as the sim does, so a real rig's run can be watched and recorded.

Bad frames never stop the service: the tap they belong to fails with the error naming the problem, and
a request for that tap gets it as an error reply; frames for no known tap are logged and dropped.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np

from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import TAXELS_POOL, PinsSettings
from edgetrace.services.pins.source import FrameSource
from edgetrace.services.pins.source_replay import ReplaySource
from edgetrace.services.pins.source_usb import UsbSource
from edgetrace.services.pins.source_zenoh import ZenohSource
from edgetrace.services.pins.taps import TapCollector
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import EdgetraceError, HardwareError, RequestTimeout
from edgetrace.shared.messages import Array
from edgetrace.shared.rig_messages import Empty, Frame, NeutralReply, TapEvent, TapTaxels, TaxelsRequest

log = logging.getLogger(__name__)

RETRY_S = 1.0


def make_source(settings: PinsSettings, bus: Bus, rig: str,
                expected_shape: Callable[[], tuple[int, ...] | None] = lambda: None) -> FrameSource:
    """The frame source ``settings.source.source`` names; zenoh frames of another shape than
    ``expected_shape()`` (the neutral frame's) are dropped as they arrive."""
    kind = settings.source.source
    if kind == "zenoh":
        return ZenohSource(bus, rig, expected_shape)
    if kind == "usb":
        return UsbSource(settings.source)
    return ReplaySource(settings.source.device)


class PinsService:
    """Wires a source, the tap events and the two queryables around one TapCollector."""

    def __init__(self, bus: Bus, settings: PinsSettings, rig: str) -> None:
        self.bus, self.settings, self.rig = bus, settings, rig
        self.collector = TapCollector(self._extractor, keep=settings.keep_taps)
        self.source = make_source(settings, bus, rig, self._neutral_shape)
        self.rejected = 0
        own_camera = settings.source.source != "zenoh"
        self._republish = bus.publisher(keys.frames(rig)) if settings.publish_frames and own_camera else None
        self._stop = threading.Event()
        self._pump = threading.Thread(target=self._run, name="pins-frames", daemon=True)

    def _extractor(self, image: np.ndarray, previous: TapExtractor | None) -> TapExtractor:
        return TapExtractor(image, detect=self.settings.detect, track=self.settings.track,
                            previous=previous.neutral_pins if previous else None)

    def _neutral_shape(self) -> tuple[int, ...] | None:
        """The shape frames must have: the neutral's, or any while a recapture is pending (the sim may
        have changed its sensor, and with it the camera)."""
        neutral = self.collector.neutral
        if neutral is None or self.collector.recapture_pending:
            return None
        return tuple(neutral.extractor.shape)

    def start(self) -> None:
        self.bus.subscribe(keys.tap_events(self.rig), TapEvent, self._on_event)
        self.bus.serve_keyed(keys.tap_taxels(self.rig, "*"), TaxelsRequest, self._taxels, pool=TAXELS_POOL)
        self.bus.serve(keys.neutral(self.rig), Empty, self._neutral, side_effect=True)
        self.source.connect()
        self._pump.start()
        log.info("pins serving %s from %s", keys.tap_taxels(self.rig, "*"), self.source.name)

    def close(self) -> None:
        self._stop.set()
        if self._pump.is_alive():
            self._pump.join(timeout=2.0)
        self.source.disconnect()

    def _on_event(self, _key: str, event: TapEvent) -> None:
        try:
            self.collector.on_event(event)
        except EdgetraceError as exc:
            log.warning("tap event refused: %s", exc)

    def _run(self) -> None:
        """Feed every frame of the source to the collector until stopped or the recording ends."""
        while not self._stop.is_set():
            try:
                item = self.source.read(timeout_s=0.2)
            except HardwareError as exc:
                log.error("%s; retrying in %.0f s", exc, RETRY_S)
                self._stop.wait(RETRY_S)
                continue
            if item is None:
                if self.source.exhausted:
                    log.info("%s has no more frames", self.source.name)
                    return
                continue
            try:
                placed = self.collector.add_frame(item.image, tap_id=item.tap_id, index=item.index,
                                                  stamp_s=item.stamp_s)
                if placed is not None and self._republish is not None:
                    self._republish(Frame(tap_id=placed[0], index=placed[1], stamp_s=item.stamp_s,
                                          image=Array.of(item.image)))
            except EdgetraceError as exc:
                self.rejected += 1
                log.warning("frame rejected: %s", exc)

    def _taxels(self, key: str, request: TaxelsRequest) -> TapTaxels:
        _rig, tap_id = keys.parse_tap_taxels(key)
        wait_s = min(request.timeout_s, self.settings.max_wait_s)
        try:
            result = self.collector.wait(tap_id, wait_s)
        except RequestTimeout as exc:
            if wait_s < request.timeout_s:
                raise RequestTimeout(f"{exc} (the pins service waits at most {wait_s:g} s for a tap, "
                                     f"whatever timeout_s asks)") from exc
            raise
        return TapTaxels(tap_id=tap_id, taxels=Array.of(result.taxels), pins_found=result.pins_found,
                         frames_used=result.frames_used, peak_frame=result.peak_frame)

    def _neutral(self, _request: Empty) -> NeutralReply:
        neutral = self.collector.recapture()
        return NeutralReply(pins_found=len(neutral.extractor.neutral_pins), stamp_s=neutral.stamp_s)


def setup(bus: Bus) -> Callable[[], None]:
    """run_service's setup: settings from the environment, then serve; returns the closer."""
    service = PinsService(bus, PinsSettings.from_env(), rig_name())
    service.start()
    return service.close
