"""The simulated TacTip responds for physical reasons: contact, edges, angle, height, compliance, rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import square, taxels

from edgetrace.shared.rig_messages import Pose
from edgetrace.sim.rig import SimRig, SimSettings

ANGLES_DEG = (-45, -30, -15, 0, 15, 30, 45)
# offsets from the edge along the perpendicular line (+x = free space, -x = on the object)
LINE_MM = np.array(
    [-8, -6, -4, -3, -2, -1.5, -1, -0.75, -0.5, -0.25, 0, 0.25, 0.5, 0.75, 1, 1.5, 2, 3, 4, 6, 8]
)


def tap_at(rig: SimRig, x: float, y: float = 0.0, deg: float = 0.0) -> np.ndarray:
    return taxels(rig.tap(Pose(x_mm=x, y_mm=y, theta_rad=math.radians(deg))))


def mean_tap(rig: SimRig, x: float, deg: float = 0.0, n: int = 4) -> np.ndarray:
    """Taxels averaged over ``n`` repeated noisy taps: at a real TacTip's magnitudes (pins move a fraction of
    their spacing) and noise (~1 px per taxel) one tap's 254-dim difference is noise-dominated, so the noisy
    checks compare patterns measured as an experimenter would, averaging a few taps (noise / √n)."""
    return np.mean([tap_at(rig, x, deg=deg) for _ in range(n)], axis=0)


def repeat_distance(rig: SimRig, x: float, n: int = 6) -> float:
    """Mean Euclidean distance between taxels of repeated noisy taps at one pose (the noise floor)."""
    reps = np.array([tap_at(rig, x) for _ in range(n)])
    return float(np.mean([np.linalg.norm(reps[i] - reps[j]) for i in range(n) for j in range(i + 1, n)]))


def test_tap_shape_and_frames(noisy: SimRig) -> None:
    tap = noisy.tap(Pose(x_mm=0.0, y_mm=0.0))
    s = noisy.settings
    assert len(tap.frames) == s.frames_per_tap >= 5
    assert tap.pins_px.shape == (s.frames_per_tap, 127, 2) and noisy.tactip.pins == 127
    assert all(f.dtype == np.uint8 and f.shape == (s.height, s.width) for f in tap.frames)
    # bright dots at the true pin centres, dark background between them
    frame, pins = tap.frames[3], np.rint(tap.pins_px[3]).astype(int)
    assert np.median(frame[pins[:, 1], pins[:, 0]]) > 150
    assert np.median(frame) < 60


def test_free_space_moves_no_pin_beyond_noise(clean: SimRig, noisy: SimRig) -> None:
    far = clean.tap(Pose(x_mm=40.0, y_mm=0.0))
    assert np.max(np.abs(far.pins_px - far.pins_px[0])) < 1e-9
    free = np.array([tap_at(noisy, 40.0) for _ in range(4)])
    sigma = noisy.settings.pin_noise_px * math.sqrt(2)
    assert np.all(np.abs(free) < 6 * sigma)
    assert np.std(free) == pytest.approx(sigma, rel=0.25)
    on_edge = tap_at(noisy, 0.0)
    assert np.abs(on_edge).max() > 10 * sigma


def test_flat_area_is_rotation_invariant_compared_with_edges(clean: SimRig, noisy: SimRig) -> None:
    flat = [tap_at(clean, -35.0, deg=d) for d in (0, 20, 45, 90)]
    assert np.abs(flat[0]).max() > 3.0  # it is in contact
    edge_vs_off = np.linalg.norm(tap_at(clean, 0.0) - tap_at(clean, 3.0))
    rotations = max(np.linalg.norm(a - b) for a in flat for b in flat)
    assert rotations < 0.05 * edge_vs_off
    noisy_flat = [mean_tap(noisy, -35.0, deg=d) for d in (0, 45, 90)]
    noisy_rot = max(np.linalg.norm(a - b) for a in noisy_flat for b in noisy_flat)
    noisy_edge = np.linalg.norm(mean_tap(noisy, 0.0) - mean_tap(noisy, 3.0))
    assert noisy_rot < 0.7 * noisy_edge


def _profile(rig: SimRig, deg: float, n: int = 1) -> np.ndarray:
    ref = mean_tap(rig, 0.0, deg=deg, n=n)
    return np.array([np.linalg.norm(mean_tap(rig, x, deg=deg, n=n) - ref) for x in LINE_MM])


@pytest.mark.parametrize("deg", ANGLES_DEG)
def test_dissimilarity_has_one_clear_minimum_at_the_edge(clean: SimRig, noisy: SimRig, deg: float) -> None:
    exact = _profile(clean, deg)
    low = int(np.argmin(exact))
    assert abs(LINE_MM[low]) <= 0.5
    # a single minimum: strictly falling towards it and rising after it (no noise)
    assert np.all(np.diff(exact[: low + 1]) < 0) and np.all(np.diff(exact[low:]) > 0)
    measured = _profile(noisy, deg, n=4)
    assert abs(LINE_MM[int(np.argmin(measured))]) <= 0.5
    floor = float(np.min(measured))
    assert measured[LINE_MM == -3][0] > 1.5 * floor and measured[LINE_MM == 3][0] > 1.5 * floor


def test_rotation_changes_the_pattern_smoothly(clean: SimRig, noisy: SimRig) -> None:
    degs = np.arange(0, 46, 3)
    pats = np.array([tap_at(clean, 0.0, deg=float(d)) for d in degs])
    steps = np.linalg.norm(np.diff(pats, axis=0), axis=1)
    assert steps.max() < 2.0 * np.median(steps)
    total = np.linalg.norm(pats[-1] - pats[0])
    assert total > 1.5 * repeat_distance(noisy, 0.0) / 2  # the noise floor of 4-tap means
    assert np.all(np.linalg.norm(pats - pats[0], axis=1)[1:] > 0)


@pytest.mark.parametrize(
    "change",
    [{"height_mm": 2.0}, {"compliance": 0.5}, {"edge_radius_mm": 3.0}],
    ids=["edge height", "compliance", "edge rounding"],
)
def test_confounders_change_the_pattern_measurably(clean: SimRig, change: dict) -> None:
    """Noisy on-edge patterns (4-tap means) of the changed stimulus are told apart from the plain one's."""
    n = 6
    with SimRig(square(), seed=21) as plain, SimRig(square(**change), seed=22) as changed:
        a = np.array([mean_tap(plain, 0.0) for _ in range(n)])
        b = np.array([mean_tap(changed, 0.0) for _ in range(n)])
    within = [np.linalg.norm(s[i] - s[j]) for s in (a, b) for i in range(n) for j in range(i + 1, n)]
    cross = [np.linalg.norm(p - q) for p in a for q in b]
    assert np.mean(cross) - np.mean(within) > 4 * np.std(within) / math.sqrt(len(within) / 3)
    with SimRig(square(**change), seed=11, settings=SimSettings(noise_scale=0.0)) as exact:
        change_px = np.linalg.norm(tap_at(exact, 0.0) - tap_at(clean, 0.0))
    # larger than the noise of a few taxels (each scatters by √2 × the per-frame pin noise)
    assert change_px > 3 * math.sqrt(2) * SimSettings().pin_noise_px


def test_shallower_top_means_shallower_contact() -> None:
    """Tap depth is fixed in the work frame: the banana's ends (top lower) are touched less or not at all."""
    with SimRig("banana", seed=1, settings=SimSettings(noise_scale=0.0)) as rig:
        ends = rig.stimulus.outline_mm if rig.stimulus else np.zeros((1, 2))
        middle = np.abs(tap_at(rig, -10.0)).mean()
        far_end = ends[np.argmax(np.linalg.norm(ends, axis=1))]
        towards_middle = np.mean(ends, axis=0) - far_end
        inward = far_end + 8.0 * towards_middle / np.linalg.norm(towards_middle)
        end_signal = np.abs(tap_at(rig, float(inward[0]), float(inward[1]))).mean()
    assert end_signal < 0.5 * middle


def test_same_seed_same_frames_other_seed_other_noise() -> None:
    def run(seed: int) -> list:
        with SimRig(square(), seed=seed) as rig:
            taps = [rig.tap(Pose(x_mm=x, y_mm=0.0)) for x in (0.0, -2.0)]
        return taps

    a, b, c = run(5), run(5), run(6)
    for ta, tb in zip(a, b, strict=True):
        assert all(np.array_equal(fa, fb) for fa, fb in zip(ta.frames, tb.frames, strict=True))
        assert np.array_equal(ta.pins_px, tb.pins_px) and ta.pose == tb.pose
    for ta, tc in zip(a, c, strict=True):
        assert not np.array_equal(ta.frames[0], tc.frames[0])
        assert not np.allclose(ta.pins_px, tc.pins_px)
        assert ta.pose != tc.pose


def test_measured_taxel_scatter_is_about_one_pixel(noisy: SimRig) -> None:
    """Repeated taps at one pose scatter each taxel by about a pixel, like a real rig (paper σn = 1.14)."""
    on_edge = np.array([tap_at(noisy, 0.0) for _ in range(12)])
    scatter = float(np.mean(np.std(on_edge, axis=0, ddof=1)))
    assert 0.7 < scatter < 1.4


def test_neutral_is_one_frame_out_of_contact(noisy: SimRig) -> None:
    neutral = noisy.neutral()
    assert len(neutral.frames) == 1 and neutral.pins_px.shape == (1, 127, 2)
    rest = noisy.rest_px
    assert np.abs(neutral.pins_px[0] - rest).max() < 6 * noisy.settings.pin_noise_px
