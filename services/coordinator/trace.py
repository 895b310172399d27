"""The explicit state of one trace, as the decision core reads and returns it: edge points so far, the
start, the exploration direction, the sensor angle, and the pin-movement levels measured at bootstrap.

Conventions: the trace goes anticlockwise, so the object is on the left of the exploration direction and
every localisation line points outward (its right normal). ``r`` is the position along that line minus the
edge's, so r > 0 is over free space and the corrective move is −r.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from edgetrace.shared.rig_messages import Pose


class Phase(StrEnum):
    """Why a tap was taken (recorded with each tap and line)."""

    REFERENCE = "reference"
    TRIANGLE = "triangle"
    BOOTSTRAP_LINE = "bootstrap_line"
    LOCALISE = "localise"
    LINE = "line"
    RECENTRE = "recentre"


class Contact(StrEnum):
    """Whether a line of taps touched the object: not at all, all along, or across the edge."""

    NONE = "none"
    ALL = "all"
    EDGE = "edge"
    UNKNOWN = ""


class EdgeSource(StrEnum):
    """How an edge estimate was found."""

    LINE = "line"
    PREDICTION = "prediction"


@dataclass(frozen=True)
class Frame:
    """Where a localisation happens: a point on the exploration line, the outward normal, the sensor angle."""

    point: np.ndarray
    normal: np.ndarray
    theta: float

    def pose(self, offset_mm: float = 0.0) -> Pose:
        """The pose ``offset_mm`` along the outward normal from the frame's point."""
        at = self.point + offset_mm * self.normal
        return Pose(x_mm=float(at[0]), y_mm=float(at[1]), theta_rad=float(self.theta))


@dataclass(frozen=True)
class CornerLine:
    """A line across the edge beside a corner (rules.CornerStart): its frame, where its taps were along the
    frame's normal, their taxels (kept so that it can be read again against another reference) and where
    its pin energy put the edge along it."""

    frame: Frame
    positions_mm: np.ndarray
    taxels: np.ndarray
    crossing_mm: float


@dataclass(frozen=True)
class Levels:
    """Pin movement ‖taxels‖ measured at bootstrap: over free space, pressing on the object (the two ends
    of the bootstrap line) and at the reference tap, taken on the edge. Rules set their thresholds from
    these, so no threshold is a constant of one sensor."""

    free: float
    pressing: float
    reference: float

    def contrast(self, sigma_n_px: float) -> float:
        """How much more the pins move pressing than in free space, in units of the taxel noise σn."""
        return (self.pressing - self.free) / max(sigma_n_px, 1e-9)

    def coverage(self, norm: float) -> float:
        """How far a tap moving the pins by ``norm`` is from free space to pressing, in pin energy
        (‖taxels‖², whose noise part is the same everywhere and cancels): 0 free, 1 pressing, ½ for a dome
        centred on a straight edge (half its contact on the object)."""
        span = self.pressing**2 - self.free**2
        return (norm**2 - self.free**2) / span if span > 0 else float("nan")

    def between_free_and_pressing(self, fraction: float) -> float:
        return self.free + fraction * abs(self.pressing - self.free)

    def between_free_and_reference(self, fraction: float) -> float:
        return self.free + fraction * (self.reference - self.free)


@dataclass(frozen=True)
class Calibration:
    """What the run measured of its sensor at the reference pose: the reference tap, and the taxel noise
    σn (px; None: the model's default)."""

    reference: np.ndarray
    sigma_n_px: float | None = None


@dataclass(frozen=True)
class TraceState:
    """Everything the decisions depend on; changed only by returning a new state."""

    start: Pose
    origin: np.ndarray
    tangent0: np.ndarray
    direction: np.ndarray
    theta: float
    edges: tuple[np.ndarray, ...] = ()
    levels: Levels | None = None
    steps: int = 0
    taps: int = 0
    lines_offered: int = 0
    lines_added: int = 0
    model_taps: int = 0
    restarts: int = 0
    first_start: Pose | None = None
    """Where the trace first started, once it has started again elsewhere."""
    tap_depth_mm: float | None = None
    """The depth every tap presses to once a rule deepened the taps (None: the settings' depth)."""
    start_half_mm: float | None = None
    """Where the bootstrap line's pin energy crossed half way from free space to pressing (mm along it; the
    reference tap is at 0), None until then or if it did not cross (rules.EnergyLabels)."""
    start_judged: bool = False
    """This start was judged at the usual depth before its taps were deepened: not judged again."""
    start_line: Frame | None = None
    """The bootstrap line's frame while a rule may still start again beside it (rules.CornerStart)."""
    line_steps: tuple[int, ...] = ()
    """The steps at which the model could not localise and a line was taken."""
    first_contacts: tuple[Contact, ...] = ()
    """How the first line at each of ``line_steps`` touched the object (NONE: the tap was outside the edge;
    ALL: the trace had stepped onto the object)."""
    crossed_steps: tuple[int, ...] = ()
    """The ``line_steps`` at which some line crossed the edge (or could not tell); at the others every line
    touched nothing or pressed all along (rules.LostEdge)."""

    def missed_steps(self, last: int) -> tuple[int, ...]:
        """Of the last ``last`` steps, those at which lines were taken and none crossed the edge."""
        return tuple(s for s in self.line_steps if s > self.steps - last and s not in self.crossed_steps)

    @classmethod
    def at(cls, start: Pose) -> TraceState:
        """The state before the reference tap at ``start`` (the first step goes along +y)."""
        return cls(start=start, origin=np.array([start.x_mm, start.y_mm], dtype=float),
                   tangent0=np.array([0.0, 1.0]), direction=np.array([0.0, 1.0]), theta=start.theta_rad)

    def with_edge(self, point: np.ndarray) -> TraceState:
        return self.replace(edges=(*self.edges, np.asarray(point, dtype=float)))

    def replace(self, **changes: object) -> TraceState:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]
