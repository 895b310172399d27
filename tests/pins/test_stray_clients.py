"""Stray clients cannot starve the pins service: long taxels waits run on threads of their own with a
server-side cap, and forged frames are dropped as they arrive instead of stalling the frame pump."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from edgetrace.services.pins import source_zenoh
from edgetrace.services.pins.settings import TAXELS_POOL
from edgetrace.services.pins.source_zenoh import MAX_QUEUED, ZenohSource
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.messages import Array, decode, encode
from edgetrace.shared.rig_messages import Frame, Pose, TapReply, TapRequest, TapTaxels, TaxelsRequest

pytestmark = pytest.mark.integration
RIG = "sim"
STRAYS = 12


def _tap(bus: Bus, x_mm: float) -> tuple[TapReply, TapTaxels]:
    """A real tap, as the coordinator makes it (its timeouts)."""
    reply = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=x_mm, y_mm=0.0)), TapReply,
                        timeout_s=30.0)
    taxels = bus.request(keys.tap_taxels(RIG, reply.tap_id), TaxelsRequest(timeout_s=10.0), TapTaxels,
                         timeout_s=12.0)
    return reply, taxels


def _frame(tap_id: int, image: np.ndarray) -> Frame:
    return Frame(tap_id=tap_id, index=0, stamp_s=0.0, image=Array.of(image))


def test_long_stray_taxels_waits_do_not_starve_a_real_tap(router, bus: Bus) -> None:
    assert STRAYS < TAXELS_POOL
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins", EDGETRACE_PINS_MAX_WAIT_S="60")
    with Bus(router.config) as stray:
        # sent before the real tap, each waits up to 60 s for tap 2, which only comes after tap 1
        wait = encode(TaxelsRequest(timeout_s=60.0))
        pending = [stray.session.get(keys.tap_taxels(RIG, 2), payload=wait, timeout=70.0)
                   for _ in range(STRAYS)]
        first, taxels = _tap(bus, -6.0)
        assert first.tap_id == 1 and taxels.pins_found > 0
        assert all(p.try_recv() is None for p in pending)  # every stray still waits for tap 2
        second, again = _tap(bus, -1.0)
        replies = [reply for p in pending for reply in p]
    assert second.tap_id == 2 and len(replies) == STRAYS
    answers = [decode(r.ok.payload.to_bytes(), TapTaxels) for r in replies if r.ok is not None]
    assert len(answers) == STRAYS and all(a.tap_id == 2 for a in answers)
    assert all(np.array_equal(a.taxels.numpy(), again.taxels.numpy()) for a in answers)


def test_the_server_caps_how_long_a_taxels_request_waits(router, bus: Bus) -> None:
    router.spawn("edgetrace.services.pins", wait_for="pins", EDGETRACE_PINS_MAX_WAIT_S="0.5")
    with pytest.raises(RemoteError) as capped:
        bus.request(keys.tap_taxels(RIG, 999), TaxelsRequest(timeout_s=60.0), TapTaxels, timeout_s=30.0)
    assert capped.value.code == "timeout"
    assert "tap 999 not complete after 0.5 s" in capped.value.message
    assert "waits at most 0.5 s for a tap, whatever timeout_s asks" in capped.value.message


def test_forged_frames_do_not_stall_the_frame_pump(router, bus: Bus) -> None:
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins")
    first, _ = _tap(bus, -6.0)
    publish = bus.publisher(keys.frames(RIG))
    noise = np.random.default_rng(0).integers(0, 255, size=(320, 320), dtype=np.uint8)
    for i in range(100):  # tiny frames, and frames of the right size for taps that never started
        publish(_frame(1000 + i, np.full((8, 8), 128, np.uint8)))
        publish(_frame(5000 + 7 * i, noise))
    reply, taxels = _tap(bus, -1.0)
    assert reply.tap_id == first.tap_id + 1 and taxels.frames_used == reply.frames and taxels.pins_found > 0


def test_the_zenoh_source_drops_frames_of_the_wrong_kind_as_they_arrive(bus: Bus, caplog,
                                                                        monkeypatch) -> None:
    monkeypatch.setattr(source_zenoh, "LOG_EVERY_S", 1e9)  # one log line for the whole burst, however slow
    source = ZenohSource(bus, RIG, expected_shape=lambda: (320, 320))
    source.connect()
    publish = bus.publisher(keys.frames(RIG))
    good = np.random.default_rng(1).integers(0, 255, size=(320, 320), dtype=np.uint8)
    forged = [np.zeros((8, 8), np.uint8), np.zeros((320, 320), np.float32), np.zeros((320, 320, 3), np.uint8),
              np.zeros((240, 320), np.uint8), np.zeros((4096, 2), np.uint8)]
    with caplog.at_level(logging.WARNING, logger="edgetrace.services.pins.source_zenoh"):
        for i in range(100):
            publish(_frame(i, forged[i % len(forged)]))
        publish(_frame(7, good))
        got = source.read(timeout_s=10.0)
    try:
        assert got is not None and got.tap_id == 7 and np.array_equal(got.image, good)
        assert source.dropped == 100
        [drop] = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
        assert "dropped 1 frame(s)" in drop and "[8, 8]" in drop
    finally:
        source.disconnect()
    assert MAX_QUEUED >= 60  # a sim tap's frames (at most 60) always fit in the queue
