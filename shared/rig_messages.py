"""Messages of the rig: the arm keys (served identically by the sim and the ABB bridge), camera
frames, per-tap taxels from the pins service, and the sim's ground truth."""

from __future__ import annotations

import math
from typing import Literal

from shared.messages import Array, Message, check_finite

N_PINS = 127
N_TAXELS = 2 * N_PINS


class Pose(Message):
    """Planar sensor pose in the work frame: x, y in mm, θ in rad (z is fixed by the rig)."""

    x_mm: float
    y_mm: float
    theta_rad: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_finite(x_mm=self.x_mm, y_mm=self.y_mm, theta_rad=self.theta_rad)


class MoveRequest(Message):
    pose: Pose


class TapRequest(Message):
    """Move above ``pose``, press to the tap depth (the rig's setting unless given) and back."""

    pose: Pose
    depth_mm: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.depth_mm is not None and not (math.isfinite(self.depth_mm) and 0.0 < self.depth_mm <= 10.0):
            raise ValueError(f"depth_mm must be in (0, 10] mm; got {self.depth_mm}")


class Empty(Message):
    """A request that carries nothing (pose, clear, list, info…)."""


class StopRequest(Message):
    reason: str = ""


class PoseReply(Message):
    """The pose the arm reached (or holds); ``stopped`` is true while a stop is in force."""

    pose: Pose
    stopped: bool = False


class TapReply(Message):
    tap_id: int
    pose: Pose
    started_s: float
    ended_s: float
    frames: int = 0


class TapEvent(Message):
    """Published on ``arm/tap_event``: a tap's start and end (or failure). ``frames`` is the number of
    frames the rig published for the tap when it knows it (the sim), else 0."""

    tap_id: int
    phase: Literal["start", "end", "failed"]
    stamp_s: float
    pose: Pose
    frames: int = 0


class Frame(Message):
    """One camera frame of a tap: a grayscale image (uint8, H×W)."""

    tap_id: int
    index: int
    stamp_s: float
    image: Array


class TaxelsRequest(Message):
    """Wait up to ``timeout_s`` for a tap's taxels; the pins service caps the wait at its ``max_wait_s``
    (EDGETRACE_PINS_MAX_WAIT_S, 15 s by default) whatever this asks."""

    timeout_s: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.timeout_s) and 0.0 < self.timeout_s <= 60.0):
            raise ValueError(f"timeout_s must be in (0, 60]; got {self.timeout_s}")


class TapTaxels(Message):
    """One tap as the model sees it: ``taxels`` = [dx(127), dy(127)] px at the peak frame, plus quality."""

    tap_id: int
    taxels: Array
    pins_found: int
    frames_used: int
    peak_frame: int


class NeutralReply(Message):
    pins_found: int
    stamp_s: float


class Truth(Message):
    """The stimulus in the work frame, for scoring only: closed CCW outline (N×2 mm)."""

    name: str
    outline_mm: Array
    height_mm: float
    start_mm: Array
