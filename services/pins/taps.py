"""Taps as the pins service sees them: the frames between a tap's start and end events, tracked as they
arrive, and the taxels of each completed tap kept for the last ``keep`` taps.

A tap is complete at its end event once the ``frames`` frames that event announces have arrived (at once
when ``frames`` is 0, as on the real rig where frames come from our own camera). Frames from the sim carry
their tap id; camera frames carry none and belong to the tap open when they arrive. Frame 0 of a tap is
out of contact: it is the neutral frame when none is set yet or a recapture is pending.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from edgetrace.services.pins.errors import NoFrames
from edgetrace.services.pins.extract import TapExtractor, TapResult, TapTrack
from edgetrace.shared.errors import Conflict, EdgetraceError, HardwareError, NotFound, RequestTimeout
from edgetrace.shared.rig_messages import TapEvent

log = logging.getLogger(__name__)

START_GRACE_S = 0.2

ExtractorFactory = Callable[[np.ndarray, "TapExtractor | None"], TapExtractor]


@dataclasses.dataclass
class _Tap:
    tap_id: int
    track: TapTrack | None = None
    received: int = 0
    expected: int = 0
    ended: bool = False
    error: EdgetraceError | None = None
    result: TapResult | None = None

    @property
    def done(self) -> bool:
        return self.result is not None or self.error is not None


@dataclasses.dataclass(frozen=True)
class Neutral:
    """The neutral frame in force: its extractor and when it was captured."""

    extractor: TapExtractor
    stamp_s: float


class TapCollector:
    """Thread-safe: events and frames may arrive on different threads; ``wait`` blocks for one tap."""

    def __init__(self, make_extractor: ExtractorFactory, *, keep: int = 64) -> None:
        self._make = make_extractor
        self._keep = keep
        self._taps: OrderedDict[int, _Tap] = OrderedDict()
        self._forgotten_below = -1
        self._open: int | None = None
        self._graced: int | None = None
        self._last_start: int | None = None
        self._neutral: Neutral | None = None
        self._recapture = False
        self._idle: tuple[np.ndarray, float] | None = None
        self._changed = threading.Condition()

    @property
    def neutral(self) -> Neutral | None:
        return self._neutral

    @property
    def recapture_pending(self) -> bool:
        """The next tap's frame 0 will become the neutral (which may show another sensor)."""
        return self._recapture

    def on_event(self, event: TapEvent) -> None:
        """A tap event from the arm (start, end or failed)."""
        with self._changed:
            if event.phase == "start":
                self._start(event.tap_id)
            elif event.phase == "end":
                self._end(event.tap_id, event.frames)
            else:
                self._fail(event.tap_id, HardwareError(f"the arm reported tap {event.tap_id} failed"))
            self._changed.notify_all()

    def _start(self, tap_id: int) -> None:
        if tap_id in self._taps or tap_id <= self._forgotten_below:
            self._restart_ids(tap_id)
        self._taps[tap_id] = _Tap(tap_id)
        self._open = tap_id
        self._last_start = tap_id
        self._evict()

    def _restart_ids(self, tap_id: int) -> None:
        """A start for an id already seen: the rig service restarted (its ids begin again at 1) or repeated
        a start. The new tap begins afresh; every kept tap from ``tap_id`` up is from before and is dropped,
        so no later id of the new run is answered with an old tap's result."""
        stale = [t for t in self._taps if t >= tap_id]
        for old in stale:
            del self._taps[old]
        self._forgotten_below = min(self._forgotten_below, tap_id - 1)
        if self._open is not None and self._open >= tap_id:
            self._open = None
        log.warning("tap %d started again (the rig service restarted?): dropped %d earlier tap(s) with ids "
                    "from %d up", tap_id, len(stale), tap_id)

    def _end(self, tap_id: int, frames: int) -> None:
        tap = self._taps.get(tap_id)
        if tap is None:
            self._taps[tap_id] = tap = _Tap(tap_id)
            tap.error = NotFound(f"tap {tap_id} ended but its start was never seen (did the pins service "
                                 "start mid-tap?)", field="tap_id")
        tap.ended, tap.expected = True, frames
        if self._open == tap_id:
            self._open = None
        self._settle(tap)

    def _fail(self, tap_id: int, error: EdgetraceError) -> None:
        tap = self._taps.setdefault(tap_id, _Tap(tap_id))
        tap.ended = True
        if not tap.done:
            tap.error = error
        if self._open == tap_id:
            self._open = None

    def add_frame(self, image: np.ndarray, *, tap_id: int | None = None, index: int | None = None,
                  stamp_s: float | None = None) -> tuple[int, int] | None:
        """One frame; with ``tap_id`` (sim) it must belong to that running tap, without (camera) it joins
        the open tap or, between taps, becomes the latest idle frame. Returns (tap id, index in the tap)
        of a frame that joined a tap, None for an idle one. Raises naming what is wrong."""
        stamp = time.time() if stamp_s is None else stamp_s
        with self._changed:
            if tap_id is None:
                if self._open is None:
                    self._set_idle(image, stamp)
                    return None
                tap_id = self._open
            tap = self._running(tap_id, index)
            placed = (tap_id, tap.received)
            try:
                self._track(tap, image, stamp)
            except EdgetraceError as exc:
                tap.error = exc
                raise
            finally:
                tap.received += 1
                self._settle(tap)
                self._changed.notify_all()
            return placed

    def _running(self, tap_id: int, index: int | None) -> _Tap:
        if self._may_overtake(tap_id):
            # a frame may overtake its start event when the two arrive on different threads
            self._graced = tap_id
            self._changed.wait_for(lambda: tap_id in self._taps, timeout=START_GRACE_S)
        tap = self._taps.get(tap_id)
        if tap is not None and tap.ended and index == 0:
            # frame 0 of a tap whose id an earlier, finished tap had: its own start may still be on the way
            self._changed.wait_for(lambda: self._taps.get(tap_id) is not tap, timeout=START_GRACE_S)
            tap = self._taps.get(tap_id)
        if tap is None:
            raise NotFound(f"frame {index} is for unknown tap {tap_id} (no start event seen)", field="tap_id")
        if tap.ended and (tap.expected == 0 or tap.received >= tap.expected):
            raise Conflict(f"frame {index} is for tap {tap_id}, which has finished", field="tap_id")
        if index is not None and index != tap.received:
            raise Conflict(f"tap {tap_id}: frame {index} arrived where frame {tap.received} was due",
                           field="index")
        return tap

    def _may_overtake(self, tap_id: int) -> bool:
        """Whether a frame for unknown ``tap_id`` may be ahead of its start event: only the next tap's
        (any, before the first start), and only once per id, so frames with forged ids cost no waiting.
        The next tap follows the last start, not the highest id kept: a restarted rig numbers from 1 again,
        below the taps kept from before it."""
        if tap_id in self._taps or tap_id == self._graced:
            return False
        if not self._taps or self._last_start is None:
            return tap_id > self._forgotten_below
        return tap_id == self._last_start + 1

    def _track(self, tap: _Tap, image: np.ndarray, stamp: float) -> None:
        if tap.error is not None:
            return
        if tap.received == 0:
            if self._neutral is None or self._recapture:
                self._capture(image, stamp)
            self._set_idle(image, stamp)
            if self._neutral is None:
                raise Conflict("no neutral frame yet")
            tap.track = self._neutral.extractor.begin(f"tap {tap.tap_id}")
        if tap.track is None:
            raise Conflict(f"tap {tap.tap_id} has no frame 0")
        tap.track.add(image)

    def _settle(self, tap: _Tap) -> None:
        """Finish ``tap`` if its end has come and all its announced frames have arrived."""
        if tap.done or not tap.ended or (tap.expected and tap.received < tap.expected):
            return
        try:
            if tap.track is None:
                raise NoFrames(f"tap {tap.tap_id} has no frames: nothing to extract")
            tap.result = tap.track.result()
        except EdgetraceError as exc:
            tap.error = exc
        tap.track = None
        self._evict()

    def _evict(self) -> None:
        """Keep the last ``keep`` taps (completed or not): bounded memory whatever the arm does."""
        while len(self._taps) > self._keep:
            old, tap = self._taps.popitem(last=False)
            self._forgotten_below = max(self._forgotten_below, old)
            if self._open == old:
                self._open = None
            log.debug("forgot tap %d (done=%s)", old, tap.done)

    def _set_idle(self, image: np.ndarray, stamp: float) -> None:
        self._idle = (image, stamp)
        if self._neutral is None:
            self._capture(image, stamp)

    def _capture(self, image: np.ndarray, stamp: float) -> Neutral:
        previous = self._neutral.extractor.neutral_pins if self._neutral else None
        extractor = self._make(image, self._neutral.extractor if self._neutral else None)
        self._neutral = Neutral(extractor, stamp)
        self._recapture = False
        log.info("neutral frame captured: %d pins (%s order)", len(extractor.neutral_pins),
                 "kept" if previous is not None else "canonical")
        return self._neutral

    def recapture(self) -> Neutral:
        """Recapture the neutral from the latest out-of-contact frame now, and again from the next tap's
        frame 0 (the freshest view of the sensor in air). Raises NotFound when no frame was seen yet."""
        with self._changed:
            self._recapture = True
            if self._idle is None:
                raise NotFound("no frame seen yet: the neutral will be the next tap's frame 0")
            neutral = self._capture(*self._idle)
            self._recapture = True
            return neutral

    def wait(self, tap_id: int, timeout_s: float) -> TapResult:
        """The result of tap ``tap_id`` once it is complete; raises its error, NotFound if it is no
        longer kept, RequestTimeout if it is not complete within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                tap = self._taps.get(tap_id)
                if tap is None and tap_id <= self._forgotten_below:
                    raise NotFound(f"tap {tap_id} is no longer kept (the last {self._keep} taps are)",
                                   field="tap_id")
                if tap is not None and tap.done:
                    if tap.error is not None:
                        raise tap.error
                    assert tap.result is not None
                    return tap.result
                left = deadline - time.monotonic()
                if left <= 0:
                    state = "was never seen" if tap is None else (
                        f"has {tap.received} frames" + (f" of {tap.expected}" if tap.expected else "")
                        + (", ended" if tap.ended else ", still running"))
                    raise RequestTimeout(f"tap {tap_id} not complete after {timeout_s} s: it {state}")
                self._changed.wait(left)
