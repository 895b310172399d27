"""The issue's accuracy targets on the simulator's own frames: ~50 taps of varied poses on and off the
edges of the circle and the flower, at the default settings. Truth is the sim's pins_px."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import TrackSettings
from edgetrace.services.pins.tracker import assign
from edgetrace.shared.rig_messages import Pose

sim_rig = pytest.importorskip("edgetrace.sim.rig")

TAPS_PER_STIMULUS = 25
SIM = sim_rig.SimSettings()  # the sim's defaults, as the issue asks


@dataclasses.dataclass
class Run:
    taxel_err: list[np.ndarray] = dataclasses.field(default_factory=list)
    disp_err: list[np.ndarray] = dataclasses.field(default_factory=list)
    found: list[int] = dataclasses.field(default_factory=list)
    peak_ok: list[bool] = dataclasses.field(default_factory=list)
    failed_at_default: int = 0


def poses(rng: np.random.Generator, n: int) -> list[Pose]:
    """Across the edge (x from 12 mm inside to 8 mm outside), a little along it, any angle to ±45°."""
    return [Pose(x_mm=float(rng.uniform(-12, 8)), y_mm=float(rng.uniform(-4, 4)),
                 theta_rad=float(rng.uniform(-0.8, 0.8))) for _ in range(n)]


@pytest.fixture(scope="module")
def run() -> Run:
    out = Run()
    rng = np.random.default_rng(11)
    for stimulus in ("circle", "flower"):
        with sim_rig.SimRig(stimulus, seed=3, settings=SIM) as rig:
            neutral = rig.neutral()
            # min_pins=1 so every frame is measured; the default's verdict is counted separately
            extractor = TapExtractor(neutral.frames[0], track=TrackSettings(min_pins=1))
            default = TapExtractor(neutral.frames[0])
            order = assign(extractor.neutral_pins, neutral.pins_px[0], 0.5 * extractor.tracker.spacing)
            assert np.all(order >= 0)
            for pose in poses(rng, TAPS_PER_STIMULUS):
                tap = rig.tap(pose)
                result = extractor.extract(tap.frames)
                try:
                    default.extract(tap.frames)
                except Exception:
                    out.failed_at_default += 1
                true = tap.pins_px[:, order]
                true_disp = true - true[0]
                peak = true_disp[result.peak_frame]
                out.taxel_err.append(result.taxels - np.concatenate([peak[:, 0], peak[:, 1]]))
                est = result.positions - result.positions[0]
                seen = np.isfinite(est[..., 0])
                out.disp_err.append((est - true_disp)[seen].ravel())
                out.found += list(seen.sum(axis=1))
                true_mean = np.linalg.norm(true_disp, axis=2).mean(axis=1)
                out.peak_ok.append(true_mean[result.peak_frame] >= 0.9 * true_mean.max())
    return out


def test_extracted_taxels_match_the_true_pin_displacements(run):
    rms = float(np.sqrt(np.mean(np.concatenate(run.taxel_err) ** 2)))
    print(f"taxel RMS error vs sim truth over {len(run.taxel_err)} taps: {rms:.3f} px")
    assert rms < 0.3


def test_tracked_displacements_match_on_every_frame(run):
    rms = float(np.sqrt(np.mean(np.concatenate(run.disp_err) ** 2)))
    print(f"per-frame displacement RMS error over found pins: {rms:.3f} px")
    assert rms < 0.3


def test_all_pins_found_on_nearly_every_frame(run):
    found = np.array(run.found)
    share = float(np.mean(found == 127))
    print(f"all {127} pins found on {share:.2%} of {len(found)} frames (fewest {found.min()}); "
          f"{run.failed_at_default} taps fail at the default min_pins")
    assert share >= 0.999


def test_the_peak_frame_is_the_true_peak(run):
    assert np.mean(run.peak_ok) >= 0.95


def test_a_fast_press_keeps_every_pin_and_its_identity():
    """At 7 frames a tap pins step about twice as far between frames (close to the gate): the tracker's
    neighbour-predicted second matching keeps every pin, each on its own true track."""
    rng = np.random.default_rng(5)
    found, err = [], []
    with sim_rig.SimRig("flower", seed=4, settings=sim_rig.SimSettings(frames_per_tap=7)) as rig:
        neutral = rig.neutral()
        extractor = TapExtractor(neutral.frames[0], track=TrackSettings(min_pins=1))
        order = assign(extractor.neutral_pins, neutral.pins_px[0], 0.5 * extractor.tracker.spacing)
        for pose in poses(rng, 12):
            tap = rig.tap(pose)
            result = extractor.extract(tap.frames)
            found += list(np.isfinite(result.positions[..., 0]).sum(axis=1))
            true = tap.pins_px[:, order]
            seen = np.isfinite(result.positions[..., 0])
            err.append((result.positions - true)[seen].ravel())
    assert np.mean(np.array(found) == 127) >= 0.99
    assert float(np.max(np.abs(np.concatenate(err)))) < 1.0  # no pin took a neighbour's track
