"""Pin extraction on the sensor family's frames: the 331-pin tip and a random draw with lens distortion
and whole-frame shake. Every pin is found and the taxels match the sim's true pin displacements."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.tracker import assign
from edgetrace.shared.rig_messages import Pose

sim_rig = pytest.importorskip("edgetrace.sim.rig")
sensor = pytest.importorskip("edgetrace.sim.sensor")

TAPS = 12
DISTORTED_AND_SHAKEN = "random:13"  # 217 pins, 462×346, k1 −0.10, shake 0.46 px, jitter 0.58 px, 13 frames


def _taps(spec: str) -> tuple[int, list[int], np.ndarray]:
    """Pin count, pins found per frame, and the taxel errors against the shake-free truth over TAPS
    varied taps."""
    rng = np.random.default_rng(11)
    found, errors = [], []
    with sim_rig.SimRig("flower", seed=3, sensor=spec) as rig:
        neutral = rig.neutral()
        extractor = TapExtractor(neutral.frames[0])
        assert extractor.pins == rig.profile.pins
        order = assign(extractor.neutral_pins, neutral.pins_px[0], 0.5 * extractor.tracker.spacing)
        assert np.all(order >= 0) and len(set(order.tolist())) == extractor.pins
        for _ in range(TAPS):
            pose = Pose(x_mm=float(rng.uniform(-12, 8)), y_mm=float(rng.uniform(-4, 4)),
                        theta_rad=float(rng.uniform(-0.8, 0.8)))
            tap = rig.tap(pose)
            result = extractor.extract(tap.frames)  # the default min_pins: a lost pin would fail the tap
            assert result.taxels.shape == (2 * extractor.pins,)
            found += list(np.isfinite(result.positions[..., 0]).sum(axis=1))
            true = tap.pins_px[:, order]
            if tap.shake_px is not None:  # the extractor takes the camera's shake out (register.py)
                true = true - tap.shake_px[:, None, :]
            peak = (true - true[0])[result.peak_frame]
            errors.append(result.taxels - np.r_[peak[:, 0], peak[:, 1]])
    return extractor.pins, found, np.concatenate(errors)


@pytest.mark.parametrize("spec", ["tactip-331", DISTORTED_AND_SHAKEN])
def test_every_pin_is_found_and_taxels_match_the_truth(spec: str) -> None:
    profile = sensor.profile(spec)
    if spec == DISTORTED_AND_SHAKEN:
        assert profile.imaging.distortion < -0.05 and profile.noise.shake_px > 0.2
    pins, found, errors = _taps(spec)
    assert pins == profile.pins
    assert min(found) == pins  # every pin on every frame
    rms = float(np.sqrt(np.mean(errors**2)))
    print(f"{spec}: {pins} pins, taxel RMS error {rms:.3f} px, worst {np.abs(errors).max():.3f} px")
    assert rms < 0.3 and np.abs(errors).max() < 1.0
