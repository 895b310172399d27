"""Messages of the run's event stream, published by whoever runs the policy on
``rig/{rig}/coordinator/events``: one RunEvent per entry of the run record (a tap, the model's prediction
of it, a line, an edge estimate), one when the phase changes, and one at the run's start and end.

An observer (``edgetrace view``, services/observe) needs nothing else to draw a run live or to record it:
each event carries exactly one of its optional parts, and ``seq`` counts the run's events from 0 so a
gap shows a lost one.
"""

from __future__ import annotations

from typing import Any

import msgspec

from edgetrace.shared.messages import Array, Message
from edgetrace.shared.rig_messages import Pose

KINDS = ("start", "tap", "prediction", "line", "edge", "phase", "end")


class RunStart(msgspec.Struct, kw_only=True):
    """The run's settings (PolicySettings fields), what it traces, and the stimulus outline when the rig
    knows it (the sim; none on a real rig)."""

    settings: dict[str, Any]
    stimulus: str | None = None
    seed: int | None = None
    rig: str = ""
    model: str = ""
    start: Pose
    outline_mm: Array | None = None


class TapDone(msgspec.Struct, kw_only=True):
    """One tap of the record: where it was asked for and reached, and the pins' displacement."""

    index: int
    tap_id: int
    phase: str
    step: int
    commanded: Pose
    reached: Pose
    taxels: Array
    pins_found: int
    started_s: float
    ended_s: float


class PredictionDone(msgspec.Struct, kw_only=True):
    """What the model said of tap ``index`` (None where it gave a non-finite value)."""

    index: int
    r_mm: float | None
    phi: float | None
    r_sd_mm: float | None
    revision: int


class LineDone(msgspec.Struct, kw_only=True):
    """A line of taps across the edge: the taps (indices), where they lay along it, the edge found on it,
    and whether the model took it (``added``, ``revision`` −1 when it was not offered). ``contact``: "none"
    (it touched nothing), "all" (it pressed the object all along), "edge" (it crossed the edge), or ""
    (not judged: no contact gate, or kept out because its pin energy never crossed half way)."""

    step: int
    phase: str
    taps: list[int]
    centre_mm: list[float]
    direction: list[float]
    positions_mm: list[float]
    edge_mm: float
    phi: float
    bracketed: bool
    added: bool
    revision: int
    contact: str = ""
    labels: str = ""
    """"" edge placed by the model's dissimilarity; "energy" by the coordinator from pin energy."""


class EdgeDone(msgspec.Struct, kw_only=True):
    """An edge estimate, found on a line ("line") or from one tap's prediction ("prediction")."""

    step: int
    x_mm: float
    y_mm: float
    source: str


class PhaseDone(msgspec.Struct, kw_only=True):
    """The run entered ``phase`` (reference, triangle, bootstrap_line, localise, line, recentre) at
    ``step``."""

    phase: str
    step: int


class RunEnd(msgspec.Struct, kw_only=True):
    """How the run ended and its metrics (errors only when the rig knows the truth)."""

    completed: bool
    reason: str
    steps: int
    taps_total: int
    taps_in_model: int
    lines_added: int
    wall_s: float
    mean_error_mm: float | None = None
    sd_error_mm: float | None = None


class RunEvent(Message):
    """One event of run ``run_id``: exactly one of ``start``, ``tap``, ``prediction``, ``line``, ``edge``,
    ``phase``, ``end`` is set; ``seq`` numbers the run's events from 0, ``stamp_s`` is when it was sent."""

    run_id: str
    seq: int
    stamp_s: float
    start: RunStart | None = None
    tap: TapDone | None = None
    prediction: PredictionDone | None = None
    line: LineDone | None = None
    edge: EdgeDone | None = None
    phase: PhaseDone | None = None
    end: RunEnd | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        present = [k for k in KINDS if getattr(self, k) is not None]
        if len(present) != 1:
            raise ValueError(f"a RunEvent must carry exactly one of {list(KINDS)}; got {present or 'none'}")
        if self.seq < 0:
            raise ValueError(f"seq must be >= 0; got {self.seq}")

    @property
    def kind(self) -> str:
        """Which part the event carries."""
        return next(k for k in KINDS if getattr(self, k) is not None)

    @property
    def body(self) -> Any:
        return getattr(self, self.kind)
