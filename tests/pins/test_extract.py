"""Per-tap extraction on synthetic frames: taxels, the lost-pin policy, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.services.pins.errors import BadFrame, NoFrames, TooFewPins
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import TrackSettings
from edgetrace.services.pins.tracker import assign

from .synth import hex_pins, render, tap_frames

W, H = 320, 320


@pytest.fixture(scope="module")
def extractor() -> TapExtractor:
    return TapExtractor(render(hex_pins(W, H), W, H, rng=np.random.default_rng(0)))


def true_taxels(extractor: TapExtractor, truth: np.ndarray, peak: int) -> np.ndarray:
    order = assign(extractor.neutral_pins, truth[0], 5.0)
    disp = truth[peak, order] - truth[0, order]
    return np.concatenate([disp[:, 0], disp[:, 1]])


def test_taxels_are_the_displacement_at_the_peak_frame(extractor):
    frames, truth = tap_frames(W, H, frames=11, seed=5, centre=(190, 150))
    result = extractor.extract(frames, "tap 1")
    true_mean = np.linalg.norm(truth - truth[0], axis=2).mean(axis=1)
    assert result.peak_frame == int(np.argmax(true_mean))
    assert (result.pins_found, result.frames_used, result.filled_pins) == (127, 11, 0)
    assert result.taxels.shape == (254,)
    err = result.taxels - true_taxels(extractor, truth, result.peak_frame)
    assert np.sqrt(np.mean(err**2)) < 0.3
    assert np.abs(result.taxels).max() > 3.0


def test_a_pin_lost_at_the_peak_is_filled_from_its_neighbouring_frames_and_reported(extractor):
    frames, truth = tap_frames(W, H, frames=11, seed=6)
    peak = 5
    victim = int(assign(truth[0], extractor.neutral_pins[40:41], 5.0).argmax())
    hidden = truth[peak].copy()
    hidden[victim] = np.nan
    frames[peak] = render(hidden, W, H, rng=np.random.default_rng(9))
    result = extractor.extract(frames, "tap 2")
    assert result.peak_frame == peak
    assert result.pins_found == 126
    assert result.filled_pins == 1
    assert np.isnan(result.positions[peak, 40]).all()
    expected = (truth[peak - 1, victim] + truth[peak + 1, victim]) / 2 - truth[0, victim]
    assert abs(result.taxels[40] - expected[0]) < 0.3
    assert abs(result.taxels[127 + 40] - expected[1]) < 0.3


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((240, 320), np.uint8), "frame is 320×240 px but the neutral frame is 320×320"),
        (np.zeros((W, H), np.float32), "uint8 H×W grayscale array; got float32"),
        (np.zeros((W, H, 3), np.uint8), r"got uint8 \[320, 320, 3\]"),
        (np.full((W, H), 7, np.uint8), "blank"),
        (np.full((W, H), 255, np.uint8), "blank"),
        (np.where(np.eye(W, dtype=bool), 0, 255).astype(np.uint8), "saturated"),
        ([[1, 2], [3, 4]], "got list"),
    ],
)
def test_bad_frames_are_refused_naming_the_tap_frame_and_problem(extractor, image, match):
    track = extractor.begin("tap 7")
    with pytest.raises(BadFrame, match=match) as info:
        track.add(image)
    assert "tap 7 frame 0" in str(info.value)
    assert track.frames == 0


def test_too_few_pins_names_the_tap_and_count(extractor):
    pins = hex_pins(W, H)
    pins[:20] = np.nan
    track = extractor.begin("tap 8")
    with pytest.raises(TooFewPins, match="tap 8 frame 0: found 107 of 127 pins, fewer than the 120"):
        track.add(render(pins, W, H, rng=np.random.default_rng(1)))


def test_min_pins_is_a_setting():
    neutral = render(hex_pins(W, H), W, H, rng=np.random.default_rng(0))
    lenient = TapExtractor(neutral, track=TrackSettings(min_pins=100))
    pins = hex_pins(W, H)
    pins[:20] = np.nan
    result = lenient.extract([render(pins, W, H, rng=np.random.default_rng(2)),
                              render(hex_pins(W, H), W, H, rng=np.random.default_rng(3))])
    assert result.pins_found == 107


def test_a_tap_with_no_frames_is_an_error(extractor):
    with pytest.raises(NoFrames, match="tap 3 has no frames"):
        extractor.extract([], "tap 3")


def test_a_blank_neutral_frame_is_refused():
    with pytest.raises(BadFrame, match="neutral frame: frame is blank"):
        TapExtractor(np.zeros((W, H), np.uint8))
