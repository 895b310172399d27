"""What the decision core returns (actions for the driver to carry out) and the views it decides on.

Actions are plain values: the driver matches on their type, carries them out against the rig and the
model, and hands what it observed back to the core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgetrace.services.coordinator.trace import Contact, EdgeSource, Frame, Phase, TraceState
from edgetrace.shared.rig_messages import Pose


@dataclass(frozen=True)
class Correct:
    """Localisation: tap again here (moved by the predicted r)."""

    pose: Pose


@dataclass(frozen=True)
class AcceptEdge:
    """An edge estimate to keep."""

    point: np.ndarray
    source: EdgeSource


@dataclass(frozen=True)
class CollectLine:
    """The model is wrong here: collect a line of taps across the edge."""


@dataclass(frozen=True)
class Turn:
    """Retry this step turned toward the object (the step overshot a corner)."""

    reason: str


@dataclass(frozen=True)
class KeepOut:
    """Keep the line in the record but not in the model; ``edge_mm`` is where its pin energy falls through
    the reference tap's level, if it does, else its end nearest the edge; ``reason`` says why (the log)."""

    edge_mm: float
    contact: Contact
    reason: str = "the line did not cross the edge"


@dataclass(frozen=True)
class LabelLine:
    """Ask the model to label the line without learning from it, predicting taps within this distance of
    the edge, before deciding whether to add it."""

    predict_within_mm: float


@dataclass(frozen=True)
class AddLine:
    """Give the line to the model."""


@dataclass(frozen=True)
class Explained:
    """The model already explains the line: use its edge, do not add it."""

    edge_mm: float


@dataclass(frozen=True)
class Retake:
    """Take the line again, centred ``centre_mm`` along its normal from the frame's point."""

    centre_mm: float


@dataclass(frozen=True)
class CrossLine:
    """Bootstrap: the line barely felt the object (it may have run along the edge): take another across
    the start at right angles to it, and keep whichever felt the object more."""

    reason: str


@dataclass(frozen=True)
class Deepen:
    """Bootstrap: the object is felt only faintly against the taxel noise: start again where the trace
    started, with a fresh model, every tap pressing to ``depth_mm`` (deeper than the rig's usual)."""

    reason: str
    depth_mm: float


@dataclass(frozen=True)
class Recentre:
    """The start looks like a corner (``frame``: the bootstrap line's, at the corner): find the straight
    edge that leaves it from lines beside it (``asides_mm`` from the corner; see rules.CornerStart) and
    start the trace again on it, ``start_mm`` from the corner, with a fresh model (a line that does not
    cross the edge is moved half its width toward it, up to ``retakes`` times; the crossings must lie
    within ``straight_mm`` of a line, the farthest dropped down to three, or else one misread). With
    ``reread`` the lines are read again against a reference tap taken at the new start
    (``core.reread_start``)."""

    reason: str
    frame: Frame
    asides_mm: tuple[float, ...]
    straight_mm: float
    retakes: int
    start_mm: float
    reread: bool = False


@dataclass(frozen=True)
class StartAgain:
    """Start the trace again at ``start``, with a fresh model (bootstrap included)."""

    reason: str
    start: Pose


@dataclass(frozen=True)
class Stop:
    """End the run, with a reason for the record."""

    reason: str
    completed: bool = False


@dataclass(frozen=True)
class Explore:
    """Localise next at this frame; first unwind the sensor by ``unwind_turns`` whole turns if not 0."""

    state: TraceState
    frame: Frame
    unwind_turns: int = 0


@dataclass(frozen=True)
class LocalisationView:
    """A finished localisation: the last tap's pin movement, whether its prediction was within tolerance,
    and whether this is the step's last chance (no more turns)."""

    state: TraceState
    tap_norm: float
    located: bool
    final: bool


@dataclass(frozen=True)
class LineView:
    """A line of taps before the model sees it: positions along the normal (mm) and ‖taxels‖ per tap, why
    it was taken, and how many times this line was already retaken (0: the first)."""

    state: TraceState
    positions_mm: np.ndarray
    norms: np.ndarray
    half_width_mm: float
    tolerance_mm: float
    phase: Phase = Phase.LINE
    attempt: int = 0


@dataclass(frozen=True)
class LineOutcome:
    """What became of a line: its edge (mm along the normal; the point in the plane), whether the edge was
    bracketed, what it touched, and where the line (and the step's lines before it) were centred."""

    frame: Frame
    edge_mm: float
    bracketed: bool
    contact: Contact
    centre_mm: float
    half_width_mm: float
    tried_mm: tuple[float, ...] = ()
    """Where the step's earlier lines were centred (mm along the normal), before this retake."""
    step: int = 0
    """The step the line was taken at, counted from its start (a new start counts from 0 again)."""

    @property
    def edge_point(self) -> np.ndarray:
        return self.frame.point + self.edge_mm * self.frame.normal
