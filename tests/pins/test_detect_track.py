"""Detectors and tracker on synthetic frames: accuracy, canonical order, one-to-one gated assignment."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from edgetrace.services.pins.detect import BlobDetector, ComponentsDetector
from edgetrace.services.pins.errors import TooFewPins
from edgetrace.services.pins.settings import DetectorSettings
from edgetrace.services.pins.tracker import PinTracker, assign, canonical_order

from .synth import hex_pins, render


@pytest.mark.parametrize("size", [(320, 320), (640, 480)])
@pytest.mark.parametrize("detector", [ComponentsDetector, BlobDetector])
def test_detectors_find_every_pin_to_a_fraction_of_a_pixel(size, detector):
    rng = np.random.default_rng(1)
    truth = hex_pins(*size) + rng.uniform(-0.5, 0.5, (127, 2))
    found = detector().detect(render(truth, *size, rng=rng))
    assert found.shape == (127, 2)
    dist, _ = cKDTree(found).query(truth)
    assert np.sqrt(np.mean(dist**2)) < 0.15


def test_background_removal_copes_with_a_strong_gradient():
    rng = np.random.default_rng(2)
    truth = hex_pins(320, 320)
    image = render(truth, 320, 320, rng=rng).astype(np.float64)
    image += np.linspace(0, 90, 320)[None, :]
    image = np.clip(image, 0, 255).astype(np.uint8)
    found = ComponentsDetector(DetectorSettings(background_px=31)).detect(image)
    assert len(found) == 127
    dist, _ = cKDTree(found).query(truth)
    assert dist.max() < 0.5


@pytest.mark.parametrize("rotation", [0.0, 0.1, np.pi / 6, 0.45, -0.2])
def test_canonical_order_survives_noise_shift_and_shuffling(rotation):
    rng = np.random.default_rng(3)
    base = hex_pins(320, 320, rotation=rotation)
    reference = base[canonical_order(base)]
    for _ in range(50):
        shift = rng.normal(0, 3, 2)
        noisy = base + rng.normal(0, 0.7, base.shape) + shift
        shuffled = noisy[rng.permutation(127)]
        ordered = shuffled[canonical_order(shuffled)] - shift
        assert np.abs(ordered - reference).max() < 4.0


def test_canonical_order_is_centre_then_rings():
    base = hex_pins(320, 320)
    ordered = base[canonical_order(base)]
    radius = np.linalg.norm(ordered - ordered[0], axis=1)
    spacing = np.median(radius[1:7])
    assert np.all(radius[1:7] < 1.2 * spacing)
    assert np.all(radius[7:19] > 1.4 * spacing)


def test_recaptured_neutral_keeps_the_previous_order():
    rng = np.random.default_rng(4)
    base = hex_pins(320, 320)
    first = PinTracker(base)
    moved = base + rng.normal(0, 1.0, base.shape)
    second = PinTracker(moved[rng.permutation(127)], previous=first.neutral)
    assert np.abs(second.neutral - first.neutral).max() < 5.0


def test_neutral_needs_every_pin():
    with pytest.raises(TooFewPins, match=r"shows 120 pins.*a 127-pin tip missing 7 pins"):
        PinTracker(hex_pins(320, 320)[:120])


@pytest.mark.parametrize("rings", [4, 6, 10])
def test_the_pin_count_is_the_neutral_frames(rings: int):
    """Any whole hexagonal layout is tracked at its own count, in the canonical ring order; a few rim
    glints are dropped; a required count (EDGETRACE_PINS_PINS) refuses another layout."""
    base = hex_pins(640, 640, rings=rings)
    count = 1 + 3 * rings * (rings + 1)
    assert len(base) == count
    glints = np.array([[320 + 300 * np.cos(a), 320 + 300 * np.sin(a)] for a in (0.3, 2.0, 4.1)])
    tracker = PinTracker(np.vstack([glints[:2], base[::-1], glints[2:]]))
    assert tracker.neutral.shape == (count, 2)
    centre = base[np.argmin(np.linalg.norm(base - base.mean(axis=0), axis=1))]
    np.testing.assert_allclose(tracker.neutral[0], centre)  # the centre pin first
    radius = np.linalg.norm(tracker.neutral - centre, axis=1)
    assert radius[-1] > radius[count // 2] > radius[1] > 0  # ring by ring outwards
    assert PinTracker(base, expected=count).neutral.shape == (count, 2)
    other = 331 if count == 127 else 127
    with pytest.raises(TooFewPins, match=f"shows a {count}-pin layout .* but {other} pins are expected"):
        PinTracker(base, expected=other)


def test_lost_pin_is_nan_and_never_taken_by_a_neighbour():
    base = hex_pins(320, 320)
    tracker = PinTracker(base)
    seq = tracker.sequence()
    points = tracker.neutral.copy()
    missing = 40
    shown = np.delete(points, missing, axis=0)
    out = seq.update(shown)
    assert np.isnan(out[missing]).all()
    assert np.isfinite(np.delete(out, missing, axis=0)).all()
    np.testing.assert_allclose(np.delete(out, missing, axis=0), shown)


def test_assignment_is_one_to_one_and_gated():
    reference = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    points = np.array([[1.0, 0.0], [2.0, 0.0], [40.0, 0.0]])
    match = assign(reference, points, gate_px=4.0)
    assert match[0] in (0, 1)
    assert match[2] == -1
    assert len({m for m in match if m >= 0}) == int(np.sum(match >= 0))


def test_a_steady_press_faster_than_the_gate_keeps_every_pin():
    """Every pin steps further than the gate between two frames (a fast, steady press): matched to where
    its last step would take it, each keeps its own track."""
    base = hex_pins(320, 320)
    tracker = PinTracker(base)
    seq = tracker.sequence()
    spacing = tracker.spacing
    direction = np.array([0.6, 0.8])
    offsets = [0.0, 0.3, 0.9, 1.5]  # steps 0.3, 0.6, 0.6 spacings: the last two beyond the 0.5 gate
    for k in offsets:
        out = seq.update((tracker.neutral + k * spacing * direction)[::-1])
        np.testing.assert_allclose(out, tracker.neutral + k * spacing * direction)
