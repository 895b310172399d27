"""Named departures from the paper's policy, each a small rule configured on its own.

The decision core (``core.py``) asks its rules, in order, at a few fixed decision points; the first rule
with an opinion decides, and with none the paper's Algorithms 1–4 decide. A rule overrides only the
hooks it cares about:

    reference_taps()                   → how many times to tap the reference pose (the paper: once)
    calibrate(taps)                    → the reference tap and the taxel noise σn from those taps, or None
    explore(state, step_mm)            → the next exploration point and direction, or None
    tolerance(pred, tolerance_mm)      → the localisation tolerance for this prediction
    on_bootstrap_line(levels, σn, n, depth, deepened)
                                       → after the n-th bootstrap line: cross it, tap deeper, stop, or
                                         carry on (None)
    after_bootstrap(state)             → the state the trace starts from
    on_start_edge(state, frame)        → after the bootstrap line's edge: start again beside it, or None
    on_start_settled(state, σn, depth) → the start stands: start it again tapping deeper, or None
    on_step(state)                     → after a step: start again beside the start, or None
    before_step(state)                 → before the next step: stop (the edge is lost), or None
    on_localised(view)                 → what to do with a finished localisation, or None
    contact(view)                      → whether a line touched the object, if the rule can tell
    on_line(view)                      → what to do with a line of taps before the model sees it, or None
    line_edge(view)                    → where a line added at a step has its edge, if not where the model
                                         would put it (dissimilarity to the reference), or None
    edge(state, estimates, tolerance)  → a localised step's edge from its taps' estimates, or None
    on_labels(view, labels)            → whether the model already explains the line, or None
    after_line(outcome, attempt, final)→ what follows a line: accept its edge, retake, turn; or None

A new rule is a new class here and an entry in ``RULES``; no branch of the core changes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numpy as np

from edgetrace.services.coordinator import geometry as geo
from edgetrace.services.coordinator.actions import (
    AcceptEdge,
    AddLine,
    CollectLine,
    CrossLine,
    Deepen,
    Explained,
    KeepOut,
    LabelLine,
    LineOutcome,
    LineView,
    LocalisationView,
    Recentre,
    Retake,
    StartAgain,
    Stop,
    Turn,
)
from edgetrace.services.coordinator.centring import Centring, centre_by_energy, end_means, level_crossing
from edgetrace.services.coordinator.trace import (
    Calibration,
    Contact,
    EdgeSource,
    Frame,
    Levels,
    Phase,
    TraceState,
)
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.limits import TAP_DEPTH_TEXT, is_tap_depth


class Rule:
    """A departure from the paper; every hook's default is "no opinion"."""

    name: ClassVar[str] = ""

    def reference_taps(self) -> int:
        return 1

    def calibrate(self, taps: np.ndarray) -> Calibration | None:
        return None

    def explore(self, state: TraceState, step_mm: float) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def tolerance(self, r_sd_mm: float, tolerance_mm: float) -> float:
        return tolerance_mm

    def edge(self, state: TraceState, estimates: list[np.ndarray],
             tolerance_mm: float) -> np.ndarray | None:
        return None

    def on_bootstrap_line(self, levels: Levels, sigma_n_px: float | None, attempt: int,
                          depth_mm: float | None, deepened: bool) -> CrossLine | Deepen | Stop | None:
        return None

    def after_bootstrap(self, state: TraceState) -> TraceState:
        return state

    def on_start_settled(self, state: TraceState, sigma_n_px: float | None,
                         depth_mm: float | None) -> Deepen | None:
        return None

    def on_start_edge(self, state: TraceState, frame: Frame) -> Recentre | StartAgain | None:
        return None

    def on_step(self, state: TraceState) -> Recentre | None:
        return None

    def before_step(self, state: TraceState) -> Stop | None:
        return None

    def on_localised(self, view: LocalisationView) -> CollectLine | Turn | None:
        return None

    def contact(self, view: LineView) -> Contact | None:
        return None

    def on_line(self, view: LineView) -> KeepOut | LabelLine | None:
        return None

    def on_labels(self, view: LineView, edge_mm: float, bracketed: bool, r_mm: np.ndarray,
                  predicted_r_mm: np.ndarray) -> Explained | AddLine | None:
        return None

    def line_edge(self, view: LineView) -> float | None:
        return None

    def after_line(self, outcome: LineOutcome, attempt: int,
                   final: bool) -> AcceptEdge | Retake | Turn | None:
        return None

    def as_dict(self) -> dict[str, Any]:
        return {"rule": self.name, **asdict(self)}  # type: ignore[call-overload]


def _check(ok: bool, rule: str, what: str, value: object) -> None:
    if not ok:
        raise ConfigError(f"rule {rule}: {what}; got {value!r} instead")


@dataclass(frozen=True)
class MeasureNoise(Rule):
    """The taxel noise σn of the model is measured, not assumed: the reference pose is tapped ``taps``
    times; σn is the pooled standard deviation of every taxel over those taps, and the reference tap is
    their mean (a sensor's noise is a property of the sensor, not a constant of this code)."""

    name: ClassVar[str] = "measure_noise"
    taps: int = 3
    floor_px: float = 0.05

    def __post_init__(self) -> None:
        _check(2 <= self.taps <= 20, self.name, "taps must be in [2, 20]", self.taps)
        _check(math.isfinite(self.floor_px) and self.floor_px > 0, self.name, "floor_px must be positive",
               self.floor_px)

    def reference_taps(self) -> int:
        return self.taps

    def calibrate(self, taps: np.ndarray) -> Calibration:
        sigma = float(np.sqrt(np.mean(np.var(taps, axis=0, ddof=1))))
        return Calibration(reference=taps.mean(axis=0), sigma_n_px=max(self.floor_px, sigma))


@dataclass(frozen=True)
class ContactGate(Rule):
    """Give the model only lines that cross the edge (some taps touching the object, some not): a line over
    free space would teach it that free space is an edge. A localisation whose tap touched nothing is not
    accepted. A tap touches from ``fraction`` of the way from free space to pressing (bootstrap levels), and
    a line crosses the edge only if its inner quarter also presses the object, at least ``inner_coverage``
    of the way in pin energy: a line of noise over free space, or one whose object lies at its outer end,
    otherwise counts as crossing and its edge is wherever the noise put it. A line kept out places the edge
    where its pin energy falls through the reference tap's level, if it does (a line at a grazing angle
    to a rounded edge touches at every tap, yet crosses it), else at its end nearest the edge."""

    name: ClassVar[str] = "contact_gate"
    fraction: float = 0.1
    inner_coverage: float = 0.0

    def __post_init__(self) -> None:
        _check(0 < self.fraction < 1, self.name, "fraction must be in (0, 1)", self.fraction)
        _check(0 <= self.inner_coverage < 1, self.name, "inner_coverage must be in [0, 1)",
               self.inner_coverage)

    def threshold(self, state: TraceState) -> float:
        assert state.levels is not None, "levels are measured at bootstrap"
        return state.levels.between_free_and_pressing(self.fraction)

    def on_localised(self, view: LocalisationView) -> CollectLine | None:
        if view.located and view.tap_norm <= self.threshold(view.state):
            return CollectLine()
        return None

    def contact(self, view: LineView) -> Contact:
        touching = view.norms > self.threshold(view.state)
        if touching.all():
            return Contact.ALL
        if not touching.any() or not self._inner_presses(view):
            return Contact.NONE
        return Contact.EDGE

    def _inner_presses(self, view: LineView) -> bool:
        assert view.state.levels is not None, "levels are measured at bootstrap"
        inward = np.asarray(view.norms)[np.argsort(view.positions_mm)]
        inner, _ = end_means(np.array([view.state.levels.coverage(float(n)) for n in inward]))
        return inner >= self.inner_coverage

    def on_line(self, view: LineView) -> KeepOut | None:
        contact = self.contact(view)
        if contact is Contact.EDGE:
            return None
        levels = view.state.levels
        assert levels is not None, "levels are measured at bootstrap"
        crossing = level_crossing(view.positions_mm, view.norms, levels.free, levels.pressing,
                                  levels.coverage(levels.reference))
        if crossing is not None:
            return KeepOut(edge_mm=crossing, contact=contact)
        end = float(view.positions_mm[0] if contact is Contact.NONE else view.positions_mm[-1])
        return KeepOut(edge_mm=end, contact=contact)


@dataclass(frozen=True)
class TurnRecovery(Rule):
    """A step whose line touched nothing, or whose failed localisation only grazed the object (below
    ``grazing_fraction`` of the way from free space to the reference tap's movement), overshot a corner or
    a petal tip: it is retried from the last edge point, turned toward the object by ``turn_deg`` more each
    time, at most ``turns`` times (0 for ``grazing_fraction`` turns the grazing test off). With
    ``located_grazing`` a localisation the model accepted turns too if its tap only grazes: a tap just
    past a convex corner presses a wedge of the object, and a model learnt on a straight edge may read
    it as on the edge, millimetres outside. Off in the default preset: on the benchmark it gained and
    lost runs alike (README, "How robust it is")."""

    name: ClassVar[str] = "turn_recovery"
    turns: int = 2
    turn_deg: float = 45.0
    grazing_fraction: float = 0.45
    located_grazing: bool = False

    def __post_init__(self) -> None:
        _check(self.turns >= 1, self.name, "turns must be >= 1", self.turns)
        _check(0 < self.turn_deg <= 90, self.name, "turn_deg must be in (0, 90]", self.turn_deg)
        _check(0 <= self.grazing_fraction < 1, self.name, "grazing_fraction must be in [0, 1)",
               self.grazing_fraction)
        _check(isinstance(self.located_grazing, bool), self.name, "located_grazing must be true or false",
               self.located_grazing)

    def turn_rad(self, attempt: int) -> float:
        return math.radians((attempt + 1) * self.turn_deg)

    def on_localised(self, view: LocalisationView) -> Turn | None:
        if (view.located and not self.located_grazing) or view.final or self.grazing_fraction <= 0:
            return None
        assert view.state.levels is not None
        if view.tap_norm >= view.state.levels.between_free_and_reference(self.grazing_fraction):
            return None
        if view.located:
            return Turn(reason="the model placed the edge where a tap only grazes the object (past a corner)")
        return Turn(reason="the model failed on a tap that only grazes the object (overshot a corner)")

    def after_line(self, outcome: LineOutcome, attempt: int, final: bool) -> AcceptEdge | Turn | None:
        if outcome.contact is not Contact.NONE:
            return None
        if final:
            return AcceptEdge(outcome.edge_point, EdgeSource.LINE)
        return Turn(reason="no contact along the line")


@dataclass(frozen=True)
class RetakeUnbracketed(Rule):
    """A line whose edge is not bracketed (its dissimilarity minimum falls at an end, or it did not cross
    the edge) is retaken up to ``times`` times, shifted one half width toward where the edge must be. If
    one of the step's earlier lines lies that way within a half width, the edge is between the two (one
    outside it, one on the object): the retake is centred half way to it, not on the earlier line again.
    With ``halve_from`` N that is so only from a start's step N on (-1: never): before it, a line goes
    back where it was, as the paper's would, since ``corner_start`` reads a corner from what the first
    six steps' lines teach the model (a halved retake at step 1 of the paper's flower at 10 mm steps
    changed that model, and the flower was taken for a corner)."""

    name: ClassVar[str] = "retake_unbracketed"
    times: int = 2
    halve_from: int = -1

    def __post_init__(self) -> None:
        _check(self.times >= 1, self.name, "times must be >= 1", self.times)
        _check(isinstance(self.halve_from, int) and self.halve_from >= -1, self.name,
               "halve_from must be an integer >= -1", self.halve_from)

    def after_line(self, outcome: LineOutcome, attempt: int, final: bool) -> Retake | None:
        if outcome.bracketed or attempt >= self.times:
            return None
        way = {Contact.NONE: -1.0, Contact.ALL: 1.0}.get(outcome.contact, outcome.edge_mm - outcome.centre_mm)
        shift = math.copysign(outcome.half_width_mm, way)
        ahead = [abs(c - outcome.centre_mm) for c in outcome.tried_mm
                 if 0 < (c - outcome.centre_mm) * shift <= shift * shift + 1e-6]
        if ahead and 0 <= self.halve_from <= outcome.step:
            shift = math.copysign(0.5 * min(ahead), shift)
        return Retake(centre_mm=outcome.centre_mm + shift)


@dataclass(frozen=True)
class SkipExplained(Rule):
    """Before a line is added, the model labels it without learning (a dry run) and predicts its taps
    within ±half the line width of the edge; if every one is within the tolerance of its label the model
    already explains the line: its edge is used and it is not added (data efficiency)."""

    name: ClassVar[str] = "skip_explained"

    def on_line(self, view: LineView) -> LabelLine | None:
        if view.state.lines_added == 0:
            return None
        return LabelLine(predict_within_mm=0.5 * view.half_width_mm)

    def on_labels(self, view: LineView, edge_mm: float, bracketed: bool, r_mm: np.ndarray,
                  predicted_r_mm: np.ndarray) -> Explained | AddLine:
        if not bracketed:
            return AddLine()
        near = np.abs(r_mm) <= 0.5 * view.half_width_mm
        errors = np.abs(predicted_r_mm[near] - r_mm[near])
        if bool(np.all(errors <= view.tolerance_mm)):
            return Explained(edge_mm=edge_mm)
        return AddLine()


@dataclass(frozen=True)
class EnergyLabels(Rule):
    """A line added at a step is labelled where its pin energy crosses half way from free space to pressing
    (``centring.centre_by_energy``), measured from where the bootstrap line's did, not at its least
    dissimilar tap to the reference (the paper). Such a line is taken where the model failed, often at
    another sensor angle to the edge than the reference's, where the taps least unlike the reference are
    off the edge; pin energy hardly depends on that angle. Against the true outline, over the robustness
    benchmark's records at 1 px, the dissimilarity edge of an added line erred by a median 2.4 mm, this one
    by 1.2 (README). The bootstrap line keeps the paper's labels (the reference tap is on it, at 0), and so
    does a line whose energy does not cross half way inside it.

    With ``retakes`` N, such a line at a step is not given to the model (nor to ``skip_explained``) the
    first N times: it did not straddle the edge, so whatever labels the taps least unlike the reference
    give it are off the edge (by a median 2.6 mm in the benchmark's records at 1 px; README). It is kept out,
    its edge at its end nearest the edge, so that ``retake_unbracketed`` takes it again shifted that way;
    a line still not crossing after N retakes is given to the model as the paper would. Put this rule
    before ``skip_explained`` (rules are asked in order).

    With ``from_step`` N, the lines of a start's steps before step N keep the paper's labels and are never
    kept out: the start may still be a corner, whose bootstrap half-point says nothing of a straight
    edge's, and ``corner_start`` reads a corner from the steps the model could not localise among the
    first six."""

    name: ClassVar[str] = "energy_labels"
    from_step: int = 0
    retakes: int = 0

    def __post_init__(self) -> None:
        _check(isinstance(self.from_step, int) and self.from_step >= 0, self.name,
               "from_step must be an integer >= 0", self.from_step)
        _check(isinstance(self.retakes, int) and self.retakes >= 0, self.name,
               "retakes must be an integer >= 0", self.retakes)

    def on_line(self, view: LineView) -> KeepOut | None:
        half = self._half(view)
        if half is None or half.shift == 0 or view.attempt >= self.retakes:
            return None
        outside = half.shift < 0
        end = view.positions_mm[0] if outside else view.positions_mm[-1]
        side = "outside" if outside else "inside"
        return KeepOut(edge_mm=float(end), contact=Contact.UNKNOWN,
                       reason=f"the line's pin energy never crossed half way (it lies {side} the edge)")

    def line_edge(self, view: LineView) -> float | None:
        half = self._half(view)
        state = view.state
        if half is None or half.centre_mm is None or state.start_half_mm is None:
            return None
        edge = half.centre_mm - state.start_half_mm
        return edge if view.positions_mm[0] < edge < view.positions_mm[-1] else None

    def _half(self, view: LineView) -> Centring | None:
        """Where a step's line crosses half way in pin energy, or which way it misses (None: not judged)."""
        state = view.state
        if (view.phase is not Phase.LINE or state.levels is None or state.start_half_mm is None
                or state.steps < self.from_step):
            return None
        return centre_by_energy(view.positions_mm, view.norms, state.levels.free, state.levels.pressing)


@dataclass(frozen=True)
class ArcExploration(Rule):
    """Exploration follows the arc through the last three edge points: the next chord turns from the last
    as the last turned from the one before, at most ``max_turn_deg``."""

    name: ClassVar[str] = "arc_exploration"
    max_turn_deg: float = 30.0

    def __post_init__(self) -> None:
        _check(0 < self.max_turn_deg <= 90, self.name, "max_turn_deg must be in (0, 90]", self.max_turn_deg)

    def explore(self, state: TraceState, step_mm: float) -> tuple[np.ndarray, np.ndarray] | None:
        if len(state.edges) < 3:
            return None
        return geo.extrapolate_arc(state.edges, step_mm, math.radians(self.max_turn_deg))


@dataclass(frozen=True)
class RealignStart(Rule):
    """The sensor angle is referred to the edge direction through the first two edge points rather than
    the bootstrap gradient, so later taps meet the edge at the reference tap's angle."""

    name: ClassVar[str] = "realign_start"

    def after_bootstrap(self, state: TraceState) -> TraceState:
        return state.replace(tangent0=geo.unit(state.edges[-1] - state.edges[-2]))


@dataclass(frozen=True)
class AdaptiveTolerance(Rule):
    """The localisation tolerance grows with the predicted r uncertainty, max(tolerance, ``sd`` × r SD),
    but never past ``most_mm``: a model that barely knows where a tap is (an r SD of centimetres, its r at
    the end of its range) has not located it, however wide its uncertainty makes the tolerance."""

    name: ClassVar[str] = "adaptive_tolerance"
    sd: float = 2.0
    most_mm: float = 5.0

    def __post_init__(self) -> None:
        _check(math.isfinite(self.sd) and self.sd > 0, self.name, "sd must be a positive number", self.sd)
        _check(math.isfinite(self.most_mm) and self.most_mm > 0, self.name,
               "most_mm must be a positive number", self.most_mm)

    def tolerance(self, r_sd_mm: float, tolerance_mm: float) -> float:
        return max(tolerance_mm, min(self.sd * r_sd_mm, self.most_mm))


@dataclass(frozen=True)
class LostEdge(Rule):
    """The run stops, not completed, once at ``steps`` of the last ``window`` steps the model could not
    localise and no line crossed the edge (each touched nothing or pressed all along): the trace has lost
    the object, and without this it wanders until a tap, model or workspace limit (a weak tip on a soft
    object: 5000 taps). Over 745 benchmark runs that stayed on the edge none missed more than two in ten
    (README, "How robust it is")."""

    name: ClassVar[str] = "lost_edge"
    steps: int = 4
    window: int = 10

    def __post_init__(self) -> None:
        _check(isinstance(self.window, int) and self.window >= 1, self.name, "window must be an int >= 1",
               self.window)
        _check(isinstance(self.steps, int) and 1 <= self.steps <= self.window, self.name,
               "steps must be an int in [1, window]", self.steps)

    def before_step(self, state: TraceState) -> Stop | None:
        missed = state.missed_steps(self.window)
        if len(missed) < self.steps:
            return None
        return Stop(f"lost the edge: at {len(missed)} of the last {self.window} steps (steps "
                    f"{', '.join(map(str, missed))}) the model could not localise and no line crossed the "
                    "edge; the trace had left the object")


@dataclass(frozen=True)
class PoolTaps(Rule):
    """A localised step's edge is the mean of the edge estimates (where the tap was, less its predicted r)
    of its last ``taps`` taps, not the last one's alone, counting an earlier tap only if its estimate lies
    within the localisation tolerance of the last one's: one tap's prediction scatters by about half a
    millimetre on a sensor whose taps vary (depth, shake, hysteresis), so pooling lowers the scatter
    without a tap more, while a tap taken far from the edge, whose prediction is poorer (a long step over
    a petal), is left out. Steps before ``from_step`` (counted from each start) take the last tap's
    alone: a corner start shows itself in the first steps by failures to localise
    (``CornerStart.early_steps``), and pooling would hide them. Not in the default preset (README: with
    or without ``from_step`` it moved the benchmark's OK counts both ways)."""

    name: ClassVar[str] = "pool_taps"
    taps: int = 2
    from_step: int = 0

    def __post_init__(self) -> None:
        _check(isinstance(self.taps, int) and 2 <= self.taps <= 10, self.name, "taps must be in [2, 10]",
               self.taps)
        _check(isinstance(self.from_step, int) and self.from_step >= 0, self.name,
               "from_step must be an integer >= 0", self.from_step)

    def edge(self, state: TraceState, estimates: list[np.ndarray], tolerance_mm: float) -> np.ndarray | None:
        if state.steps < self.from_step:
            return None
        last = estimates[-1]
        near = [e for e in estimates[-self.taps:-1] if float(np.hypot(*(e - last))) <= tolerance_mm]
        return np.mean(np.asarray([*near, last], dtype=float), axis=0)


@dataclass(frozen=True)
class FeelCheck(Rule):
    """The bootstrap line must feel the object: its pressing end must move the pins more than its free
    end by ``cross_below`` × the measured σn, else (the triangle's gradient may have pointed along the
    edge) a second line is taken at right angles and the one that felt more is kept; below ``give_up`` ×
    σn on both the run stops at once, saying so, instead of tracing noise (a very soft object, a weak
    sensor or too shallow a tap).

    With ``deepen_below`` (0: never) a start whose bootstrap line felt the object less than that many
    σn, the better of two if it was crossed, is traced again from there, once, every tap pressing to
    ``deeper_mm`` (if that is deeper than the taps were): a weak tip or a soft object then moves the
    pins further above their noise, and the start-up is measured again at that depth. It waits until
    the start stands: ``corner_start`` judges a start by coverage levels set at the usual depth (a
    deeper reference tap covers a different share), so it judges first, and a deepened start is not
    judged again. Giving up does not wait: a line under ``give_up`` is taken again deeper at once. Off
    in the default preset (README)."""

    name: ClassVar[str] = "feel_check"
    cross_below: float = 8.0
    give_up: float = 3.0
    deepen_below: float = 0.0
    deeper_mm: float = 7.0

    def __post_init__(self) -> None:
        _check(math.isfinite(self.give_up) and self.give_up >= 0, self.name, "give_up must be >= 0",
               self.give_up)
        _check(math.isfinite(self.cross_below) and self.cross_below >= self.give_up, self.name,
               "cross_below must be >= give_up", self.cross_below)
        _check(math.isfinite(self.deepen_below) and self.deepen_below >= 0, self.name,
               "deepen_below must be >= 0", self.deepen_below)
        _check(is_tap_depth(self.deeper_mm), self.name, f"deeper_mm must be a tap depth {TAP_DEPTH_TEXT}",
               self.deeper_mm)

    def on_bootstrap_line(self, levels: Levels, sigma_n_px: float | None, attempt: int,
                          depth_mm: float | None, deepened: bool) -> CrossLine | Deepen | Stop | None:
        if sigma_n_px is None:
            return None
        contrast = levels.contrast(sigma_n_px)
        if attempt == 0 and contrast < self.cross_below:
            return CrossLine(f"the bootstrap line felt the object at only {contrast:.1f} σn")
        if attempt > 0 and contrast < self.give_up:
            if not deepened and (deep := self._deepen(contrast, depth_mm)) is not None:
                return deep
            return Stop(f"the sensor barely feels the object: the better of two bootstrap lines across the "
                        f"start moved the pins {contrast:.1f} σn more pressing than in free space (at least "
                        f"{self.give_up:g} needed); tap deeper (--tap-depth), or check the sensor and object")
        return None

    def on_start_settled(self, state: TraceState, sigma_n_px: float | None,
                         depth_mm: float | None) -> Deepen | None:
        if sigma_n_px is None or state.levels is None:
            return None
        return self._deepen(state.levels.contrast(sigma_n_px), depth_mm)

    def _deepen(self, contrast: float, depth_mm: float | None) -> Deepen | None:
        """Tap deeper if the line felt the object under ``deepen_below`` σn and the taps can go deeper."""
        if not contrast < self.deepen_below or (depth_mm is not None and depth_mm >= self.deeper_mm):
            return None
        return Deepen(f"the bootstrap line felt the object at only {contrast:.1f} σn (under "
                      f"{self.deepen_below:g}); starting again with taps {self.deeper_mm:g} mm deep",
                      self.deeper_mm)


@dataclass(frozen=True)
class CornerStart(Rule):
    """A start at a corner is found in one of two ways, and the trace starts again beside it, once.

    - At once: the reference tap moved the pins less than ``below`` of the way from free space to pressing
      (in pin energy; about ½ for a dome centred on a straight edge). The dome covered a wedge, and every
      straight edge would then be traced where it covers as little, millimetres outside.
    - Or by its effect: the model could not localise (a line was taken) at ``early_lines`` of the first
      ``early_steps`` steps (an obtuse corner's reference covers nearly as much as a straight edge's, and a
      smooth bump's tip as little as a corner's, so the level alone cannot tell them apart). A step whose
      first line pressed the object all along counts only beside one whose first line touched nothing:
      alone it says the trace stepped onto the object, as a long step over a curved edge does (the flower
      at 10 mm, stepping onto its petals), not that the model failed at the edge; a model learnt at a
      convex corner reads a straight edge as pressing more than its reference and puts taps outside it.

    The start is on the outline (the paper's assumption), so the edge leaving it passes through it. A line
    parallel to the bootstrap line, the first aside along the tangent, gives the edge's rough direction;
    lines at right angles to that direction, ``asides_mm`` from the corner, cross the edge at offsets linear
    in the distance (with one sensor-dependent bias, which cancels), giving the edge itself. The trace
    starts again, with a fresh model, on that edge ``start_mm`` from the corner; if the crossings are not
    within ``straight_mm`` of a line (a curved edge; the farthest are dropped down to three, as they may
    reach past the edge's other end, or else the one farthest from the line, as it may have misread the
    edge) it carries on as it was. The edge is pinned to the corner, so a
    crossing's error turns it: at ``start_mm`` it moves the start by start_mm / span of the asides, and
    the lines are spread over 15 mm (each crossing reads the edge to about ±0.5 mm).

    With ``reread`` the new start is read again before the trace starts there. Against a reference tap
    taken at it, every line beside the corner is matched where it is as far from the edge as the
    reference, so the matches run parallel to the edge; each of the two readings (energy half-points,
    matches) gives the edge's direction with the scatter of its own points about their line, and the
    start moves onto the line through the corner along their blend, each weighted by the inverse of its
    variance (``core.reread_start``). Nothing is a threshold: a noisy reading weighs little.

    The new start is on a straight edge, so its reference tap covers about as much as one; if it covers
    more than ``above``, the dome is mostly on the object and the edge found is not the one that leaves
    the start (a start mid-edge whose far lines reached past a vertex, or a bend): the trace starts again
    where it first started, as it would have without this rule. So it does if no line across the new
    start bracketed its edge (the model would have learnt nothing there: a weak tip, or a start found
    off the edge). A start judged here and then tapped deeper (``feel_check``) is not judged again: its
    deeper reference tap covers a different share of the way."""

    name: ClassVar[str] = "corner_start"
    below: float = 0.44
    above: float = 0.8
    early_steps: int = 6
    early_lines: int = 2
    asides_mm: tuple[float, ...] = (10.0, 15.0, 20.0, 25.0)
    straight_mm: float = 1.0
    retakes: int = 2
    start_mm: float = 15.0
    reread: bool = False

    def __post_init__(self) -> None:
        _check(0 < self.below < 1, self.name, "below must be in (0, 1)", self.below)
        _check(math.isfinite(self.above) and self.above > self.below, self.name, "above must exceed below",
               self.above)
        _check(self.early_steps >= 0, self.name, "early_steps must be >= 0", self.early_steps)
        _check(self.early_lines >= 1, self.name, "early_lines must be >= 1", self.early_lines)
        asides = tuple(float(a) for a in self.asides_mm)
        _check(len(asides) >= 2 and all(math.isfinite(a) and a > 0 for a in asides)
               and list(asides) == sorted(set(asides)), self.name,
               "asides_mm must be two or more increasing positive distances", self.asides_mm)
        object.__setattr__(self, "asides_mm", asides)
        _check(math.isfinite(self.straight_mm) and self.straight_mm > 0, self.name,
               "straight_mm must be positive", self.straight_mm)
        _check(self.retakes >= 0, self.name, "retakes must be >= 0", self.retakes)
        _check(math.isfinite(self.start_mm) and self.start_mm > 0, self.name, "start_mm must be positive",
               self.start_mm)
        _check(isinstance(self.reread, bool), self.name, "reread must be true or false", self.reread)

    def on_start_edge(self, state: TraceState, frame: Frame) -> Recentre | StartAgain | None:
        if state.levels is None or state.restarts > 1:
            return None
        coverage = state.levels.coverage(state.levels.reference)
        if state.restarts:
            if state.first_start is None:
                return None
            if state.lines_added == 0:
                reason = ("no line across the start beside the corner bracketed its edge, so the model "
                          "learnt nothing there; starting again where the trace first started")
            elif state.start_judged:
                return None
            elif coverage > self.above:
                reason = (f"the start beside the corner covered {coverage:.2f} of the way from free space "
                          f"to pressing (a straight edge covers about 0.5): it is on the object, not its "
                          f"edge; starting again where the trace first started")
            else:
                return None
            return StartAgain(reason, state.first_start)
        if state.start_judged or not coverage < self.below:
            return None
        return self._recentre(f"the reference tap covered {coverage:.2f} of the way from free space to "
                              f"pressing (a straight edge covers about 0.5): the start is at a corner", frame)

    def on_step(self, state: TraceState) -> Recentre | None:
        if state.restarts or state.start_line is None or state.steps > self.early_steps:
            return None
        misses = len(state.line_steps)
        at_edge = misses - state.first_contacts.count(Contact.ALL)  # steps not onto the object
        outside = Contact.NONE in state.first_contacts
        if not (at_edge >= self.early_lines or (misses >= self.early_lines and outside)):
            return None
        return self._recentre(f"the model needed lines at {misses} of the first {state.steps + 1} steps: the "
                              f"start is at a corner", state.start_line)

    def _recentre(self, reason: str, frame: Frame) -> Recentre:
        return Recentre(reason, frame, self.asides_mm, self.straight_mm, self.retakes, self.start_mm,
                        self.reread)


RULES: dict[str, type[Rule]] = {cls.name: cls for cls in (
    MeasureNoise, ContactGate, TurnRecovery, RetakeUnbracketed, SkipExplained, EnergyLabels, ArcExploration,
    RealignStart, AdaptiveTolerance, PoolTaps, FeelCheck, CornerStart, LostEdge)}


def rule_from_dict(values: dict[str, Any]) -> Rule:
    """A rule from ``{"rule": name, **parameters}``; unknown names and parameters are errors."""
    name = values.get("rule")
    if name not in RULES:
        raise ConfigError(f"rule must be one of {sorted(RULES)}; got {name!r} instead")
    cls = RULES[name]
    params = {k: v for k, v in values.items() if k != "rule"}
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(params) - known)
    if unknown:
        raise ConfigError(f"rule {name}: unknown parameters {unknown}; known: {sorted(known)}")
    try:
        return cls(**params)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"rule {name}: {exc}") from exc
