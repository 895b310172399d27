"""Tracking that holds on dense, jittery, shaken tips of the sensor family (issue 11): the lattice-anchored
prediction, the one-to-one assignment with a miss cost, the neighbour fill, and the 331-pin draw that
used to fail its taps with TooFewPins."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from edgetrace.services.pins.extract import TapExtractor, fill_lost
from edgetrace.services.pins.settings import TrackSettings
from edgetrace.services.pins.tracker import PinTracker, assign, match
from edgetrace.shared.rig_messages import Pose

from .synth import hex_pins

sim_rig = pytest.importorskip("edgetrace.sim.rig")
sensor = pytest.importorskip("edgetrace.sim.sensor")

DENSE = 1452951065  # 331 pins on a 346×260 image, shake 0.85 px: TooFewPins on 4 of 7 taps before


def test_a_missing_blob_leaves_its_pin_unmatched_not_a_chain_shifted():
    """Pins on a row 10 px apart, the middle blob missing and the rest a little off: no pin takes its
    neighbour's blob (a chain shift would match one more pin at a far greater cost)."""
    predicted = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    points = np.array([[1.0, 0.0], [21.0, 0.0], [31.0, 0.0]])
    out = match(predicted, points, np.full(4, 7.0))
    assert out.tolist() == [0, -1, 1, 2]


def test_no_blob_goes_to_two_pins():
    predicted = np.array([[0.0, 0.0], [6.0, 0.0]])
    points = np.array([[3.0, 0.0]])
    out = match(predicted, points, np.full(2, 4.0))
    assert sorted(out.tolist()) == [-1, 0]


@pytest.mark.parametrize("shake_share, known", [(0.25, True), (0.05, False)])
def test_jitter_of_a_tenth_of_the_spacing_keeps_every_pin_its_own(shake_share: float, known: bool):
    """Per-frame pin jitter of a tenth of the spacing (the family's worst is an eighth, at the rim) on a
    331-pin lattice, with a whole-frame shake the rim measures (up to ~0.75 spacings) or a small one it
    does not: every pin is found on every frame, each on its own track."""
    rng = np.random.default_rng(7)
    base = hex_pins(320, 320, rings=10)
    spacing = 12.3
    tracker = PinTracker(base + rng.normal(0, 0.1 * spacing, base.shape))
    assert abs(float(np.median(tracker.local_spacing)) - spacing) < 0.5
    order = np.argmin(np.linalg.norm(base[None] - tracker.neutral[:, None], axis=2), axis=1)
    seq = tracker.sequence()
    for _ in range(30):
        shake = rng.normal(0, shake_share * spacing, 2)
        truth = base[order] + shake + rng.normal(0, 0.1 * spacing, base.shape)
        out = seq.update(truth[rng.permutation(len(truth))], shake if known else None)
        np.testing.assert_allclose(out, truth)


def test_a_lost_pin_is_filled_from_its_neighbours_in_that_frame():
    """The skin moves a lost pin with its neighbours: lost at the peak of a uniform push, its fill is
    the push, where interpolating its own track in time would give the frames either side."""
    base = hex_pins(320, 320)
    tracker = PinTracker(base)
    push = np.array([0.0, 1.0, 4.0, 1.0, 0.0])
    positions = tracker.neutral[None] + push[:, None, None] * np.array([1.0, 0.5])
    lost = np.zeros(positions.shape[:2], dtype=bool)
    lost[2, 40] = True
    shown = positions.copy()
    shown[2, 40] = np.nan
    filled = fill_lost(shown, lost, tracker.neutral, tracker.hood, "tap")
    np.testing.assert_allclose(filled[2, 40], positions[2, 40])


@pytest.mark.parametrize("seed, jitter, pins", [(DENSE, 1.0, 331), (1446976552, 1.0, 217), (10, 2.0, 331)])
def test_dense_draws_keep_every_tap_and_every_pin_on_its_track(seed: int, jitter: float, pins: int):
    """The robustness benchmark's first failure (random:1452951065 at 1 px jitter), the 217-pin tip that
    lost the edge, and a 331-pin tip at 2 px: taps at 2–6 mm on and off the edge pass the default floor,
    every pin gets taxels, and no tracked pin is on another's track (beyond half its rest spacing from
    the sim's true pin)."""
    profile = sensor.draw(seed, pin_jitter_px=jitter)
    assert profile.pins == pins
    with sim_rig.SimRig("circle", seed=3, sensor=profile) as rig:
        rest = rig.rest_px
        gap = cKDTree(rest).query(rest, k=2)[0][:, 1]
        neutral = rig.neutral()
        extractor = TapExtractor(neutral.frames[0])
        order = assign(extractor.neutral_pins, neutral.pins_px[0], 0.5 * float(gap.min()))
        assert np.all(order >= 0)
        floor = TrackSettings().min_pins_for(pins)
        for x, depth in ((-2.0, 2.0), (0.0, 4.0), (2.0, 6.0)):
            tap = rig.tap(Pose(x_mm=x, y_mm=0.0, theta_rad=0.3), depth)
            result = extractor.extract(tap.frames)
            assert result.pins_found >= floor
            assert result.taxels.shape == (2 * pins,) and np.all(np.isfinite(result.taxels))
            off = np.linalg.norm(result.positions - tap.pins_px[:, order], axis=2)
            seen = np.isfinite(off)
            assert not np.any(off[seen] > 0.5 * np.broadcast_to(gap[order], off.shape)[seen])


@pytest.mark.parametrize("seed", [44, 109, 150])
def test_the_rim_ring_is_not_taken_for_pins(seed: int):
    """On noisy images the rim's bright ring passes the threshold as one huge region (random:44: 245×245,
    camera noise 7 grey levels), whose arcs' centroids lie among the pins and replaced a real pin in the
    neutral, or as dozens of specks (random:109: noise 7.8), which made the neutral look like a 169-pin
    tip missing 19 pins, or (random:150) more specks in a tap frame than pins, whose median region then
    was a speck and every pin was dropped as too big. Every neutral pin is a true pin, and taps pass."""
    profile = sensor.draw(seed, pin_jitter_px=1.0)
    with sim_rig.SimRig("circle", seed=3, sensor=profile) as rig:
        neutral = rig.neutral()
        extractor = TapExtractor(neutral.frames[0])
        dist, _ = cKDTree(neutral.pins_px[0]).query(extractor.neutral_pins)
        assert extractor.pins == profile.pins and dist.max() < 0.5
        for x, depth in ((-10.0, 1.0), (-6.0, 8.0)):
            result = extractor.extract(rig.tap(Pose(x_mm=x, y_mm=0.0, theta_rad=0.3), depth).frames)
            assert result.pins_found >= TrackSettings().min_pins_for(profile.pins)
