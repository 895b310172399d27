"""Benchmark section "pins": ms per frame of both detectors on simulated frames at the sim's default
resolution (320×320) and at 640×480, the tracker's assignment alone, and detect + track per frame with
the default detector (target ≤ 5 ms median at the default resolution). Ratios are against the blob
detector at the same resolution."""

from __future__ import annotations

import numpy as np

from edgetrace.services.pins.detect import BlobDetector, ComponentsDetector
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import DetectorSettings
from edgetrace.shared.bench import Measurement, summarise, time_calls
from edgetrace.shared.rig_messages import Pose

SECTION = "pins"
SIZES = ((320, 320), (640, 480))


def sim_frames(width: int, height: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """A neutral frame and one tap's frames (on the circle's edge) from the simulator at this size."""
    from edgetrace.sim.rig import SimRig, SimSettings

    with SimRig("circle", seed=0, settings=SimSettings(width=width, height=height)) as rig:
        neutral = rig.neutral().frames[0]
        return neutral, rig.tap(Pose(x_mm=-2.0, y_mm=0.0)).frames


def _cycle(fn, frames: list[np.ndarray]):
    state = {"i": 0}

    def call() -> object:
        state["i"] = (state["i"] + 1) % len(frames)
        return fn(frames[state["i"]])

    return call


def _detect_and_track(extractor: TapExtractor):
    sequence = extractor.tracker.sequence()
    return lambda image: sequence.update(extractor.detector.detect(image))


def run(quick: bool = False) -> list[Measurement]:
    repeat = 30 if quick else 300
    out: list[Measurement] = []
    for width, height in SIZES:
        neutral, frames = sim_frames(width, height)
        size = f"{width}x{height}"
        blob = summarise(SECTION, f"detect blob {size}", time_calls(
            _cycle(BlobDetector().detect, frames), repeat=repeat // 3), note="cv2.SimpleBlobDetector")
        comp = summarise(SECTION, f"detect components {size}", time_calls(
            _cycle(ComponentsDetector().detect, frames), repeat=repeat), baseline=blob,
            note="threshold + connectedComponentsWithStats, weighted centroids")
        out += [blob, comp]
        extractor = TapExtractor(neutral, detect=DetectorSettings())
        points = [extractor.detector.detect(f) for f in frames]
        sequence = extractor.tracker.sequence()
        out.append(summarise(SECTION, f"track {size}", time_calls(_cycle(sequence.update, points),
                                                                  repeat=repeat),
                             note=f"gated linear_sum_assignment, {extractor.pins} pins"))
        per_frame = time_calls(_cycle(_detect_and_track(extractor), frames), repeat=repeat)
        out.append(summarise(SECTION, f"detect+track {size}", per_frame,
                             note="default detector; target <= 5 ms at 320x320"))
    return out
