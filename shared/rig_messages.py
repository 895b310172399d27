"""Messages of the rig: the arm keys (served identically by the sim and the ABB bridge), camera
frames, per-tap taxels from the pins service, and the sim's ground truth."""

from __future__ import annotations

import math
from typing import Any, Literal

import msgspec
import numpy as np

from edgetrace.shared import keys
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.limits import check_tap_depth, check_unwind_turns
from edgetrace.shared.messages import Array, Message, check_finite, finite_array

# The pin count is not part of the protocol: a sensor has P pins (127 on the paper's TacTip, 331 on the
# larger one, any centred hexagonal number) and its taxels are 2 × P numbers (see ``taxels_array``). These
# two names are compatibility names only, for the model's messages (shared/model_messages.py), the model
# and the coordinator, which still assume the paper's tip; sim/ and services/pins do not use them.
N_PINS = 127
N_TAXELS = 2 * N_PINS


def taxels_array(arr: Array, name: str = "taxels", *, rows: bool = False) -> np.ndarray:
    """``arr`` as float64 taxels [dx(P), dy(P)] (k × 2P when ``rows``) for any P ≥ 1, finite, else
    ValueError naming ``name``: the pin count is the sensor's, not the protocol's."""
    values = finite_array(arr, name, shape=(None, None) if rows else (None,))
    width = values.shape[-1]
    if width < 2 or width % 2:
        raise ValueError(f"{name} must hold 2 × pins numbers ([dx…, dy…]); got {width}")
    return values


class Pose(Message):
    """Planar sensor pose in the work frame: x, y in mm, θ in rad (z is fixed by the rig)."""

    x_mm: float
    y_mm: float
    theta_rad: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_finite(x_mm=self.x_mm, y_mm=self.y_mm, theta_rad=self.theta_rad)


def _check_lease_id(lease_id: str | None) -> None:
    if lease_id is not None and not 0 < len(lease_id) <= 64:
        raise ValueError(f"lease_id must be 1-64 characters, or absent; got {lease_id!r}")


class MoveRequest(Message):
    """Move to ``pose`` at the approach height. ``lease_id``: the rig's lease, required while one is held."""

    pose: Pose
    lease_id: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_lease_id(self.lease_id)


class TapRequest(Message):
    """Move above ``pose``, press to the tap depth (the rig's setting unless given) and back.
    ``lease_id``: the rig's lease, required while one is held."""

    pose: Pose
    depth_mm: float | None = None
    lease_id: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.depth_mm is not None:
            check_tap_depth(self.depth_mm)
        _check_lease_id(self.lease_id)


class UnwindRequest(Message):
    """Lift, turn the sensor by ``turns`` whole turns (θ += 2π·turns) in legs within the per-move limit,
    and come back down at the same x, y. ``lease_id``: the rig's lease, required while one is held."""

    turns: int
    lease_id: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_unwind_turns(self.turns)
        _check_lease_id(self.lease_id)


class ClearRequest(Message):
    """Lift a stop or a latched hardware fault. ``lease_id``: the rig's lease, required while one is held."""

    lease_id: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_lease_id(self.lease_id)


class LeaseRequest(Message):
    """Acquire the rig's lease for ``holder`` (a name for people: "coordinator@host pid 123"), freed when
    the liveliness token at ``alive_key`` (the holder's own) goes."""

    holder: str
    alive_key: str

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < len(self.holder) <= 120 or not self.holder.isprintable():
            raise ValueError(f"holder must be 1-120 printable characters; got {self.holder[:130]!r}")
        try:
            keys.parse_alive(self.alive_key)
        except EdgetraceError as exc:
            shape = keys.alive("service", "instance", rig="rig")
            raise ValueError(f"alive_key must be a liveliness token key ({shape}, rig '{keys.NO_RIG}' for a"
                             f" rig-less holder); {exc}") from None


class LeaseReply(Message):
    """The lease granted (or released): its id, to carry in every motion request, and its holder."""

    lease_id: str
    holder: str


class ReleaseRequest(Message):
    lease_id: str


class Empty(Message):
    """A request that carries nothing (pose, clear, list, info…)."""


class StopRequest(Message):
    reason: str = ""


class PoseReply(Message):
    """The pose the arm reached (or holds), θ unwrapped; ``stopped`` is true while motion is held (a stop,
    or a latched hardware fault, whose message ``fault`` gives) until arm/clear; ``holder`` names the
    lease's holder ("" when no lease is held)."""

    pose: Pose
    stopped: bool = False
    fault: str = ""
    holder: str = ""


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
    """One tap as the model sees it: ``taxels`` = [dx(P), dy(P)] px at the peak frame (P pins, in the pins
    service's canonical order: 127 on the paper's tip), plus quality."""

    tap_id: int
    taxels: Array
    pins_found: int
    frames_used: int
    peak_frame: int

    def __post_init__(self) -> None:
        super().__post_init__()
        pins = taxels_array(self.taxels).size // 2
        if not 0 <= self.pins_found <= pins:
            raise ValueError(f"pins_found must be in 0..{pins} (the taxels' pins); got {self.pins_found}")


class NeutralReply(Message):
    pins_found: int
    stamp_s: float


class Truth(Message):
    """The stimulus in the work frame, for scoring only: closed CCW outline (N×2 mm); ``sensor`` is the sim's
    sensor profile and ``shape`` a procedural stimulus's parameters, as plain data for the run record."""

    name: str
    outline_mm: Array
    height_mm: float
    start_mm: Array
    sensor: dict[str, Any] = msgspec.field(default_factory=dict)
    shape: dict[str, Any] = msgspec.field(default_factory=dict)
