"""TapCollector: frames between start and end events, completion, waiting, bounded memory, bad input."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from edgetrace.services.pins.errors import BadFrame, NoFrames
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.taps import TapCollector
from edgetrace.shared.errors import Conflict, HardwareError, NotFound, RequestTimeout
from edgetrace.shared.rig_messages import Pose, TapEvent

from .synth import tap_frames

W, H = 320, 320
POSE = Pose(x_mm=0.0, y_mm=0.0)


def event(tap_id: int, phase: str, frames: int = 0) -> TapEvent:
    return TapEvent(tap_id=tap_id, phase=phase, stamp_s=0.0, pose=POSE, frames=frames)  # type: ignore[arg-type]


def make(image: np.ndarray, previous: TapExtractor | None) -> TapExtractor:
    return TapExtractor(image, previous=previous.neutral_pins if previous else None)


@pytest.fixture(scope="module")
def tap() -> list[np.ndarray]:
    return tap_frames(W, H, frames=6, seed=1)[0]


def run_tap(c: TapCollector, tap_id: int, frames: list[np.ndarray], *, announce: bool = True) -> None:
    c.on_event(event(tap_id, "start"))
    for i, f in enumerate(frames):
        c.add_frame(f, tap_id=tap_id, index=i)
    c.on_event(event(tap_id, "end", len(frames) if announce else 0))


def test_a_tap_completes_at_its_end_once_its_frames_arrived(tap):
    c = TapCollector(make)
    c.on_event(event(0, "start"))
    for i, f in enumerate(tap[:3]):
        c.add_frame(f, tap_id=0, index=i)
    c.on_event(event(0, "end", len(tap)))
    with pytest.raises(RequestTimeout, match=r"not complete after 0\.05 s: it has 3 frames of 6, ended"):
        c.wait(0, 0.05)
    got: list[object] = []
    waiter = threading.Thread(target=lambda: got.append(c.wait(0, 5.0)))
    waiter.start()
    for i, f in enumerate(tap[3:], start=3):
        c.add_frame(f, tap_id=0, index=i)
    waiter.join(5.0)
    result = got[0]
    assert result.frames_used == 6 and result.pins_found == 127  # type: ignore[attr-defined]
    assert c.neutral is not None


def test_frames_for_unknown_or_finished_taps_are_refused(tap):
    c = TapCollector(make)
    with pytest.raises(NotFound, match="frame 0 is for unknown tap 4"):
        c.add_frame(tap[0], tap_id=4, index=0)
    run_tap(c, 1, tap)
    with pytest.raises(Conflict, match="frame 6 is for tap 1, which has finished"):
        c.add_frame(tap[0], tap_id=1, index=6)
    with pytest.raises(Conflict, match="frame 3 arrived where frame 0 was due"):
        c.on_event(event(2, "start"))
        c.add_frame(tap[0], tap_id=2, index=3)
    assert c.wait(1, 1.0).frames_used == 6


def test_a_bad_frame_fails_its_tap_and_the_next_tap_works(tap):
    c = TapCollector(make)
    run_tap(c, 0, tap)
    c.on_event(event(1, "start"))
    c.add_frame(tap[0], tap_id=1, index=0)
    with pytest.raises(BadFrame, match="tap 1 frame 1: frame is 320×200"):
        c.add_frame(np.zeros((200, 320), np.uint8), tap_id=1, index=1)
    for i, f in enumerate(tap[2:], start=2):
        c.add_frame(f, tap_id=1, index=i)
    c.on_event(event(1, "end", len(tap)))
    with pytest.raises(BadFrame, match="tap 1 frame 1"):
        c.wait(1, 1.0)
    run_tap(c, 2, tap)
    assert c.wait(2, 1.0).pins_found == 127


def test_a_tap_with_no_frames_and_a_failed_tap_are_errors(tap):
    c = TapCollector(make)
    c.on_event(event(0, "start"))
    c.on_event(event(0, "end", 0))
    with pytest.raises(NoFrames, match="tap 0 has no frames"):
        c.wait(0, 1.0)
    c.on_event(event(1, "start"))
    c.on_event(event(1, "failed"))
    with pytest.raises(HardwareError, match="tap 1 failed"):
        c.wait(1, 1.0)


def test_only_the_last_taps_are_kept(tap):
    c = TapCollector(make, keep=3)
    for tap_id in range(5):
        run_tap(c, tap_id, tap[:2])
    with pytest.raises(NotFound, match="tap 1 is no longer kept"):
        c.wait(1, 1.0)
    assert c.wait(4, 1.0).frames_used == 2


def test_a_restarted_rig_begins_its_ids_afresh(tap, caplog):
    """The rig service's tap ids restart at 1 when it restarts: a start for an id already seen begins a
    fresh tap, and the earlier run's taps from that id up are dropped (never answered for the new run)."""
    c = TapCollector(make, keep=3)
    for tap_id in range(1, 6):
        run_tap(c, tap_id, tap[:2])
    assert c.wait(5, 1.0).frames_used == 2
    with caplog.at_level("WARNING", logger="edgetrace.services.pins.taps"):
        run_tap(c, 1, tap[:4])
    assert "tap 1 started again" in caplog.text
    assert c.wait(1, 1.0).frames_used == 4
    with pytest.raises(RequestTimeout, match=r"tap 5 not complete after 0\.05 s: it was never seen"):
        c.wait(5, 0.05)
    for tap_id in range(2, 6):
        run_tap(c, tap_id, tap[:3])
    assert c.wait(5, 1.0).frames_used == 3
    c.on_event(event(5, "start"))  # the same id started twice: the second start wins
    c.add_frame(tap[0], tap_id=5, index=0)
    with pytest.raises(RequestTimeout, match="it has 1 frames, still running"):
        c.wait(5, 0.05)


def test_camera_frames_join_the_open_tap_and_idle_frames_feed_the_neutral(tap):
    c = TapCollector(make)
    with pytest.raises(NotFound, match="no frame seen yet"):
        c.recapture()
    c.add_frame(tap[0])
    first = c.neutral
    assert first is not None
    c.on_event(event(0, "start"))
    for f in tap:
        c.add_frame(f)
    c.on_event(event(0, "end", 0))
    assert c.wait(0, 1.0).frames_used == len(tap)
    c.add_frame(tap[0])
    again = c.recapture()
    assert again is not first
    np.testing.assert_allclose(again.extractor.neutral_pins, first.extractor.neutral_pins, atol=0.5)


def test_after_a_rig_restart_below_the_kept_ids_a_frame_may_still_overtake_its_start(tap):
    """Found by make chaos (sim killed mid-run): the restarted rig's ids began at 1, below every tap kept
    from before, so "the next tap" must follow the last start, not the highest id kept; else a frame 0 that
    arrives a moment before its start event is refused and the tap ends with no frames."""
    c = TapCollector(make, keep=20)  # a pins service restarted just before: nothing evicted yet
    for tap_id in range(26, 31):
        run_tap(c, tap_id, tap[:2])
    for tap_id in range(1, 4):  # the new rig's first taps: no id collides with a kept one yet
        run_tap(c, tap_id, tap[:2])
    errors: list[Exception] = []

    def frame_first() -> None:
        try:
            c.add_frame(tap[0], tap_id=4, index=0)
        except Exception as exc:
            errors.append(exc)

    early = threading.Thread(target=frame_first)
    early.start()
    with c._changed:  # until the frame waits for its start (or was already refused)
        c._changed.wait_for(lambda: c._graced == 4 or bool(errors) or not early.is_alive(), timeout=5.0)
    c.on_event(event(4, "start"))
    early.join(5.0)
    assert errors == []
    c.add_frame(tap[1], tap_id=4, index=1)
    c.on_event(event(4, "end", 2))
    assert c.wait(4, 1.0).frames_used == 2
