"""One tap's frames → 2P taxels: pin displacement at the press's peak relative to the sensor out of contact,
laid out [dx(P), dy(P)] in the tracker's canonical order; each frame's camera shake, measured on the rim
(register.py), is taken out. The authors' code took the one frame where the mean displacement over the pins
peaks, relative to the tap's first frame; by default (``TrackSettings.average_frames``) the peak is the mean
of the frames of the press's dwell and the baseline the mean of the tap's two end frames (both out of
contact), which divides the pin jitter's share of the taxels by up to √(frames at the dwell): a camera's
frames are independent looks at the same press.
P is the sensor's pin count, read from the neutral frame (127 on the paper's tip: 254 taxels).

Lost pins (the policy): a frame showing fewer than ``min_pins`` pins fails the tap with TooFewPins naming
the tap, the frame and the count. Otherwise a pin missing from a frame is filled from its neighbours
(``fill_lost``): their mean displacement in that frame plus the pin's own offset from them, interpolated
in time between the nearest frames of the same tap where it was found (held at the ends); a pin found in
no frame fails the tap. ``TapResult.filled_pins`` counts the pins whose taxels used a filled value, and
``pins_found`` is the fewest pins found in any frame, so no filled value goes unreported.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from edgetrace.services.pins.detect import Detector, make_detector
from edgetrace.services.pins.errors import BadFrame, NoFrames, TooFewPins
from edgetrace.services.pins.register import RimRegistration
from edgetrace.services.pins.settings import DetectorSettings, TrackSettings
from edgetrace.services.pins.tracker import PinSequence, PinTracker


@dataclasses.dataclass(frozen=True)
class TapResult:
    """The taxels of one tap and their quality; ``positions`` are the tracked pins (F×P×2, NaN = lost)."""

    taxels: np.ndarray
    pins_found: int
    frames_used: int
    peak_frame: int
    filled_pins: int
    positions: np.ndarray
    window: tuple[int, ...] = ()
    """The frames averaged for the peak (the press's dwell; the peak frame alone without averaging)."""
    baseline: tuple[int, ...] = (0,)
    """The frames averaged for the sensor out of contact (the two end frames; frame 0 without averaging)."""

    def truth(self, pins: np.ndarray) -> np.ndarray:
        """The taxels that ``pins`` (F×P×2, e.g. a simulator's true positions) give by this tap's frames."""
        disp = pins[list(self.window)].mean(axis=0) - pins[list(self.baseline)].mean(axis=0)
        return np.concatenate([disp[:, 0], disp[:, 1]])


def check_frame(image: object, *, shape: tuple[int, ...] | None, track: TrackSettings,
                where: str) -> np.ndarray:
    """``image`` if it is a usable uint8 H×W frame (of ``shape`` when given), else BadFrame saying why."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 2:
        got = f"{image.dtype} {list(image.shape)}" if isinstance(image, np.ndarray) else type(image).__name__
        raise BadFrame(f"{where}: a frame must be a uint8 H×W grayscale array; got {got} instead",
                       field="image")
    if shape is not None and image.shape != shape:
        raise BadFrame(f"{where}: frame is {image.shape[1]}×{image.shape[0]} px but the neutral frame is "
                       f"{shape[1]}×{shape[0]} px", field="image")
    lo, hi = int(image.min()), int(image.max())
    if hi - lo < track.blank_contrast:
        raise BadFrame(f"{where}: frame is blank (intensities {lo}..{hi}, contrast below "
                       f"{track.blank_contrast}); is the camera covered or its light off?", field="image")
    saturated = float(np.count_nonzero(image == 255)) / image.size
    if saturated > track.saturated_fraction:
        raise BadFrame(f"{where}: frame is saturated ({saturated:.0%} of pixels at 255, more than "
                       f"{track.saturated_fraction:.0%}); lower the exposure or the light", field="image")
    return image


class TapExtractor:
    """Pins of a neutral frame (sensor in air) in canonical order; ``extract`` or ``begin`` turns taps into
    taxels. ``previous`` (an earlier neutral's pins) keeps the pin order of an earlier capture."""

    def __init__(self, neutral_image: np.ndarray, *, detect: DetectorSettings | None = None,
                 track: TrackSettings | None = None, previous: np.ndarray | None = None) -> None:
        self.track_settings = track or TrackSettings()
        image = check_frame(neutral_image, shape=None, track=self.track_settings, where="neutral frame")
        self.shape = image.shape
        self.detector: Detector = make_detector(detect)
        self.tracker = PinTracker(self.detector.detect(image), gate_px=self.track_settings.gate_px,
                                  previous=previous, expected=self.track_settings.pins)
        calibrate = getattr(self.detector, "calibrate", None)
        if calibrate is not None:  # the components detector learns a pin's dot size from the neutral
            calibrate(image, self.neutral_pins)
        self.min_pins = self.track_settings.min_pins_for(self.pins)
        self.registration = (RimRegistration(image, self.neutral_pins) if self.track_settings.register_rim
                             else None)
        if self.min_pins > self.pins:
            raise TooFewPins(f"EDGETRACE_PINS_MIN_PINS is {self.min_pins} but the neutral frame shows a "
                             f"{self.pins}-pin sensor: every tap would fail", field="neutral")

    @property
    def neutral_pins(self) -> np.ndarray:
        """The neutral frame's pins (P×2) in canonical order."""
        return self.tracker.neutral

    @property
    def pins(self) -> int:
        """The sensor's pin count, as the neutral frame shows it."""
        return len(self.tracker.neutral)

    def begin(self, label: str = "tap") -> TapTrack:
        """Start a tap whose frames arrive one at a time; ``label`` names it in errors."""
        return TapTrack(self, label)

    def extract(self, frames: list[np.ndarray], label: str = "tap") -> TapResult:
        """The taxels of a tap given all its frames at once."""
        track = self.begin(label)
        for frame in frames:
            track.add(frame)
        return track.result()


class TapTrack:
    """The pins of one tap so far: ``add`` each frame as it arrives, then ``result``."""

    def __init__(self, extractor: TapExtractor, label: str) -> None:
        self._ex = extractor
        self.label = label
        self._sequence: PinSequence = extractor.tracker.sequence()
        self._positions: list[np.ndarray] = []
        self._shifts: list[np.ndarray] = []

    @property
    def frames(self) -> int:
        return len(self._positions)

    def add(self, image: np.ndarray) -> np.ndarray:
        """Detect and track one frame; returns its pins (P×2, NaN = lost). Raises BadFrame or TooFewPins."""
        where = f"{self.label} frame {len(self._positions)}"
        ex = self._ex
        check_frame(image, shape=ex.shape, track=ex.track_settings, where=where)
        reg = ex.registration
        shift = reg.shift(image) if reg is not None else np.zeros(2)
        pins = self._sequence.update(ex.detector.detect(image), shift)
        found = int(np.count_nonzero(np.isfinite(pins[:, 0])))
        if found < ex.min_pins:
            raise TooFewPins(f"{where}: found {found} of {ex.pins} pins, fewer than the {ex.min_pins} "
                             "needed (EDGETRACE_PINS_MIN_PINS)", field="image")
        self._positions.append(pins)
        self._shifts.append(shift)
        return pins

    def result(self) -> TapResult:
        """Taxels at the frame of peak mean displacement from frame 0, lost pins filled per the policy."""
        if not self._positions:
            raise NoFrames(f"{self.label} has no frames: nothing to extract")
        positions = np.stack(self._positions)
        lost = ~np.isfinite(positions[:, :, 0])
        tracker = self._ex.tracker
        filled = (fill_lost(positions, lost, tracker.neutral, tracker.hood, self.label)
                  - np.stack(self._shifts)[:, None, :])
        if self._ex.track_settings.average_frames and len(filled) >= 3:
            base = np.array([0, len(filled) - 1])
            disp = filled - filled[base].mean(axis=0)
            window = dwell(np.linalg.norm(disp, axis=2).mean(axis=1))
        else:
            base = np.array([0])
            disp = filled - filled[0]
            window = np.array([int(np.argmax(np.linalg.norm(disp, axis=2).mean(axis=1)))])
        peak = int(window[len(window) // 2])
        at_peak = disp[window].mean(axis=0)
        taxels = np.concatenate([at_peak[:, 0], at_peak[:, 1]]).astype(np.float64)
        return TapResult(
            taxels=taxels,
            pins_found=int(positions.shape[1] - lost.sum(axis=1).max()),
            frames_used=len(positions),
            peak_frame=peak,
            filled_pins=int(np.count_nonzero(lost[0] | lost[-1] | lost[window].any(axis=0))),
            positions=positions,
            window=tuple(int(k) for k in window),
            baseline=tuple(int(k) for k in base),
        )


DWELL_SHARE = 0.9  # a frame is in the press's dwell if its smoothed displacement is within 10 % of the peak


def dwell(magnitude: np.ndarray) -> np.ndarray:
    """The frames of the press's dwell: the contiguous run about the peak of the mean pin displacement
    (smoothed over neighbouring frames, so one noisy frame neither makes nor breaks the run) that stays
    within ``DWELL_SHARE`` of it; the tap's end frames, the baseline, are never part of it."""
    inner = magnitude[1:-1]
    padded = np.pad(inner, 1, mode="edge")
    smooth = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    top = int(np.argmax(smooth))
    keep = smooth >= DWELL_SHARE * smooth[top]
    lo = hi = top
    while lo > 0 and keep[lo - 1]:
        lo -= 1
    while hi < len(inner) - 1 and keep[hi + 1]:
        hi += 1
    return np.arange(lo, hi + 1) + 1


def fill_lost(positions: np.ndarray, lost: np.ndarray, neutral: np.ndarray, hood: np.ndarray,
              label: str) -> np.ndarray:
    """Positions with each lost value filled: the mean displacement of the pin's found neighbours in that
    frame (the skin moves them together) plus the pin's own offset from them, interpolated in time from
    the frames where it was found (its difference from its neighbours changes slowly); where none of its
    neighbours was found either, its own position interpolated in time."""
    out = positions.copy()
    frames = np.arange(len(positions))
    moved = positions - neutral[None]
    padded = np.concatenate([moved, np.full((len(positions), 1, 2), np.nan)], axis=1)
    for pin in np.flatnonzero(lost.any(axis=0)):
        seen = ~lost[:, pin]
        if not seen.any():
            raise TooFewPins(f"{label}: pin {pin} was found in none of its {len(positions)} frames",
                             field="image")
        others = hood[pin][hood[pin] != pin]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no neighbour found gives NaN
            near = np.nanmean(padded[:, others], axis=1)
        offset = moved[:, pin] - near
        usable = seen & np.isfinite(offset[:, 0])
        for axis in (0, 1):
            own = np.interp(frames[~seen], frames[seen], positions[seen, pin, axis])
            if usable.any():
                rel = np.interp(frames[~seen], frames[usable], offset[usable, axis])
                spatial = neutral[pin, axis] + near[~seen, axis] + rel
                own = np.where(np.isfinite(spatial), spatial, own)
            out[~seen, pin, axis] = own
    return out
