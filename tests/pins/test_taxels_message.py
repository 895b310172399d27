"""Taxel messages carry 2 × pins numbers for whatever pin count the sensor has."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import Array, decode, encode
from edgetrace.shared.rig_messages import TapTaxels


@pytest.mark.parametrize("pins", [91, 127, 331])
def test_any_pin_count_travels(pins: int) -> None:
    msg = TapTaxels(tap_id=1, taxels=Array.of(np.arange(2.0 * pins)), pins_found=pins, frames_used=9,
                    peak_frame=4)
    assert decode(encode(msg), TapTaxels).taxels.numpy().shape == (2 * pins,)


@pytest.mark.parametrize(
    ("taxels", "found", "match"),
    [(np.zeros(253), 1, "2 × pins numbers"), (np.zeros(0), 0, "2 × pins numbers"),
     (np.zeros(254), 128, r"pins_found must be in 0\.\.127"), (np.full(254, np.nan), 127, "finite")],
)
def test_bad_taxels_are_refused(taxels: np.ndarray, found: int, match: str) -> None:
    arr = Array.of(taxels)
    raw = msgspec.msgpack.encode({"v": 1, "tap_id": 1, "pins_found": found, "frames_used": 9, "peak_frame": 4,
                                  "taxels": {"dtype": arr.dtype, "shape": arr.shape, "data": arr.data}})
    with pytest.raises(MessageError, match=match):
        decode(raw, TapTaxels)
