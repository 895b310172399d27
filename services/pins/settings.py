"""Typed settings of the pins service, read from ``EDGETRACE_PINS_*`` (e.g. EDGETRACE_PINS_DETECTOR=blob)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

from edgetrace.shared.config import from_env

ENV_PREFIX = "EDGETRACE_PINS_"
SOURCES = ("zenoh", "usb", "replay")
DETECTORS = ("components", "blob")
MIN_PINS_SHARE = 0.944  # a frame must show 94.4 % of the pins: 120 of the paper tip's 127, as before


@dataclasses.dataclass(frozen=True)
class DetectorSettings:
    """Pin detection. ``threshold`` 0 = Otsu; ``background_px`` > 0 removes an uneven background with a
    top-hat of that size first; a region over ``split_area`` × the median is split (merged pins).
    ``blob_*`` are cv2.SimpleBlobDetector parameters (bright blobs)."""

    detector: str = "components"
    threshold: int = 0
    background_px: int = 0
    min_area: float = 3.0
    max_area: float = 2000.0
    split_area: float = 1.6
    blob_min_threshold: float = 30.0
    blob_max_threshold: float = 200.0
    blob_threshold_step: float = 10.0
    blob_min_area: float = 8.0
    blob_max_area: float = 2000.0
    blob_min_circularity: float = 0.5
    blob_min_convexity: float = 0.6
    blob_min_inertia: float = 0.3

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ValueError(f"EDGETRACE_PINS_DETECTOR must be one of {list(DETECTORS)}; "
                             f"got {self.detector!r} instead")
        if not 0 <= self.threshold <= 254:
            raise ValueError(f"EDGETRACE_PINS_THRESHOLD must be 0 (Otsu) or 1-254; "
                             f"got {self.threshold} instead")
        if self.background_px < 0:
            raise ValueError(f"EDGETRACE_PINS_BACKGROUND_PX must be >= 0; got {self.background_px} instead")
        if not 0 < self.min_area < self.max_area:
            raise ValueError(f"need 0 < min_area < max_area; got {self.min_area}, {self.max_area} instead")


@dataclasses.dataclass(frozen=True)
class TrackSettings:
    """Tracking and per-tap quality: ``gate_px`` 0 = half the neutral pin spacing; ``pins`` 0 = as many
    pins as the neutral frame shows (any hexagonal count), else the count it must show; a frame with fewer
    than ``min_pins`` pins fails its tap (0 = auto, MIN_PINS_SHARE of the neutral's: 120 of 127, 313 of
    331); a blank frame has max−min below ``blank_contrast``; a saturated one has more than
    ``saturated_fraction`` of its pixels at 255."""

    gate_px: float = 0.0
    pins: int = 0
    min_pins: int = 0
    blank_contrast: int = 20
    saturated_fraction: float = 0.3
    register_rim: bool = True
    """Subtract each frame's camera shake, measured on the dome's rim outside the pins (register.py);
    off where the rim is not in view (then the shift is taken as zero anyway)."""

    def __post_init__(self) -> None:
        if self.gate_px < 0:
            raise ValueError(f"EDGETRACE_PINS_GATE_PX must be >= 0 (0 = auto); got {self.gate_px} instead")
        if self.pins < 0:
            raise ValueError("EDGETRACE_PINS_PINS must be >= 0 (0 = what the neutral shows); "
                             f"got {self.pins} instead")
        if self.min_pins < 0 or (self.pins and self.min_pins > self.pins):
            raise ValueError(f"EDGETRACE_PINS_MIN_PINS must be 0 (auto) or 1..EDGETRACE_PINS_PINS; "
                             f"got {self.min_pins} instead")

        if not 0.0 < self.saturated_fraction <= 1.0:
            raise ValueError("EDGETRACE_PINS_SATURATED_FRACTION must be in (0, 1]; "
                             f"got {self.saturated_fraction} instead")

    def min_pins_for(self, pins: int) -> int:
        """Fewest pins a frame of a ``pins``-pin sensor may show: the setting, or MIN_PINS_SHARE of them."""
        return self.min_pins if self.min_pins else math.ceil(MIN_PINS_SHARE * pins)


@dataclasses.dataclass(frozen=True)
class SourceSettings:
    """Where frames come from: ``zenoh`` (the sim's frames), ``usb`` (``device`` = index or path) or
    ``replay`` (``device`` = a video file or a folder of frames)."""

    source: str = "zenoh"
    device: str = "0"
    width: int = 640
    height: int = 480
    discard_frames: int = 5

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"EDGETRACE_PINS_SOURCE must be one of {list(SOURCES)}; "
                             f"got {self.source!r} instead")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"resolution must be positive; got {self.width}×{self.height} instead")
        if self.discard_frames < 0:
            raise ValueError(f"EDGETRACE_PINS_DISCARD_FRAMES must be >= 0; got {self.discard_frames} instead")


MAX_WAIT_S = 15.0
"""Default cap (s) on how long a taxels request waits for its tap, whatever its ``timeout_s`` asks (up to
60): a tap is complete within a second or two of its reply, and the coordinator asks with 10 s."""
TAXELS_POOL = 16
"""Taxels requests waiting at once, on threads of their own (a 17th is refused as busy): eight or more
stray waits cannot hold the threads a real tap's request needs."""


def _check_top(keep_taps: int, max_wait_s: float) -> None:
    if keep_taps < 1:
        raise ValueError(f"EDGETRACE_PINS_KEEP_TAPS must be >= 1; got {keep_taps} instead")
    if not 0.0 < max_wait_s <= 60.0:
        raise ValueError(f"EDGETRACE_PINS_MAX_WAIT_S must be in (0, 60] s; got {max_wait_s} instead")


@dataclasses.dataclass(frozen=True)
class PinsSettings:
    """Everything the service reads from the environment, grouped by concern. ``keep_taps``: taps whose
    taxels are kept; ``max_wait_s``: the server's cap on a taxels request's wait (MAX_WAIT_S);
    ``publish_frames``: republish on ``camera/frames`` every frame of a tap the service reads from its own
    camera (usb or replay; off by default), so an observer can show and record a real rig's frames."""

    source: SourceSettings = dataclasses.field(default_factory=SourceSettings)
    detect: DetectorSettings = dataclasses.field(default_factory=DetectorSettings)
    track: TrackSettings = dataclasses.field(default_factory=TrackSettings)
    keep_taps: int = 64
    max_wait_s: float = MAX_WAIT_S
    publish_frames: bool = False

    def __post_init__(self) -> None:
        _check_top(self.keep_taps, self.max_wait_s)

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> PinsSettings:
        """All groups share the one prefix, so EDGETRACE_PINS_MIN_PINS sets track.min_pins."""
        top = from_env(_Top, ENV_PREFIX, env)
        return cls(
            source=from_env(SourceSettings, ENV_PREFIX, env),
            detect=from_env(DetectorSettings, ENV_PREFIX, env),
            track=from_env(TrackSettings, ENV_PREFIX, env),
            keep_taps=top.keep_taps,
            max_wait_s=top.max_wait_s,
            publish_frames=top.publish_frames,
        )


@dataclasses.dataclass(frozen=True)
class _Top:
    """The ungrouped settings, read with the same prefix and checked the same way."""

    keep_taps: int = 64
    max_wait_s: float = MAX_WAIT_S
    publish_frames: bool = False

    def __post_init__(self) -> None:
        _check_top(self.keep_taps, self.max_wait_s)
