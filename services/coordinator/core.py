"""The decision core: Algorithms 1–4 of the paper as small functions of the trace state and what was
just observed, each returning the next action. No I/O: the driver (``driver.py``) carries the actions out.

Algorithm 4 (Bootstrap): ``triangle`` → ``bootstrap_line`` → ``orient`` → a line → ``first_localisation``
→ ``after_bootstrap``. Algorithm 1: ``next_step`` (stop, or explore). Algorithm 2 (Exploration):
``explore`` / ``turned``. Algorithm 3 (Localisation): ``after_prediction``; when it asks for a line,
``judge_line`` → (``judge_labels``) → ``after_line``. Each decision point consults the policy's rules in
order (``rules.py``); with no rule (the ``paper`` preset) the paper decides.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from edgetrace.services.coordinator import geometry as geo
from edgetrace.services.coordinator.actions import (
    AcceptEdge,
    AddLine,
    CollectLine,
    Correct,
    CrossLine,
    Deepen,
    Explained,
    Explore,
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
from edgetrace.services.coordinator.centring import (
    Centring,
    centre_by_energy,
    crossing_line,
    edge_beside_corner,
    end_means,
)
from edgetrace.services.coordinator.presets import Policy
from edgetrace.services.coordinator.rules import TurnRecovery
from edgetrace.services.coordinator.trace import (
    Calibration,
    Contact,
    CornerLine,
    EdgeSource,
    Frame,
    Levels,
    Phase,
    TraceState,
)
from edgetrace.services.model.dissimilarity import locate_edge
from edgetrace.shared.limits import turns_to_unwind
from edgetrace.shared.rig_messages import Pose


def begin(policy: Policy, start: Pose | None = None) -> TraceState:
    """The state before the reference tap (at the work origin unless ``start`` says otherwise)."""
    return TraceState.at(start or Pose(x_mm=0.0, y_mm=0.0, theta_rad=policy.settings.start_theta_rad))


def reference_pose(state: TraceState) -> Pose:
    return state.start


def reference_taps(policy: Policy) -> int:
    """How many times the reference pose is tapped (once, unless a rule measures the noise there)."""
    return max((rule.reference_taps() for rule in policy.rules), default=1)


def calibrate(policy: Policy, taps: Sequence[np.ndarray]) -> Calibration:
    """The reference tap and σn from the reference pose's taps: a rule's measurement, or the first tap
    and the model's default σn (the paper)."""
    stacked = np.stack([np.asarray(t, dtype=float) for t in taps])
    found = (c for rule in policy.rules if (c := rule.calibrate(stacked)) is not None)
    return next(found, Calibration(reference=stacked[0]))


# Algorithm 4 -------------------------------------------------------------------------------------------
def triangle(state: TraceState, policy: Policy) -> list[Pose]:
    """The three taps whose dissimilarities to the reference give the bootstrap gradient."""
    s = policy.settings
    corners = geo.triangle(state.origin + np.asarray(s.triangle_offset_mm), s.triangle_leg_mm)
    return [_pose(p, state.theta) for p in corners]


def bootstrap_line(state: TraceState, policy: Policy, reference: np.ndarray,
                   triangle_taxels: Sequence[np.ndarray]) -> tuple[np.ndarray, list[Pose]]:
    """Steepest descent of dissimilarity over the triangle, and the line of taps along it from the start."""
    s = policy.settings
    corners = geo.triangle(state.origin + np.asarray(s.triangle_offset_mm), s.triangle_leg_mm)
    dissim = [float(np.linalg.norm(t - reference)) for t in triangle_taxels]
    descent = geo.steepest_descent(corners, dissim)
    return descent, line_through_start(state, policy, descent)


def line_through_start(state: TraceState, policy: Policy, direction: np.ndarray) -> list[Pose]:
    s = policy.settings
    offsets = geo.line_positions(s.taps_per_line, s.line_half_width_mm)
    return [_pose(state.origin + o * direction, state.theta) for o in offsets]


def after_bootstrap_line(policy: Policy, levels: Levels, sigma_n_px: float | None, attempt: int,
                         state: TraceState | None = None) -> CrossLine | Deepen | Stop | None:
    """After the ``attempt``-th bootstrap line (0 first): a rule may cross it, start again tapping deeper
    (once a run: not if ``state``'s taps were deepened already), or stop the run."""
    depth = None if state is None else tap_depth(state, policy)
    deepened = state is not None and state.tap_depth_mm is not None
    found = (v for rule in policy.rules
             if (v := rule.on_bootstrap_line(levels, sigma_n_px, attempt, depth, deepened)))
    return next(found, None)


def start_settled(state: TraceState, policy: Policy, sigma_n_px: float | None) -> Deepen | None:
    """The start stands (no rule starts again elsewhere): a rule may start it again tapping deeper (once a
    run: not if the taps were deepened already)."""
    if state.tap_depth_mm is not None:
        return None
    depth = tap_depth(state, policy)
    return next((v for rule in policy.rules if (v := rule.on_start_settled(state, sigma_n_px, depth))), None)


def deepen(state: TraceState, policy: Policy, depth_mm: float, judged: bool) -> TraceState:
    """The state before a new reference tap where this start began, every tap pressing to ``depth_mm``:
    everything learnt is dropped but the taps taken; restarts and the first start are kept (a deeper
    tap is not a new start), and a start already ``judged`` where it is is not judged again."""
    return begin(policy, state.start).replace(taps=state.taps, restarts=state.restarts,
                                              first_start=state.first_start, tap_depth_mm=depth_mm,
                                              start_judged=judged)


def tap_depth(state: TraceState, policy: Policy) -> float | None:
    """How deep the next tap presses: the run's deepened depth, else the settings' (None: the rig's)."""
    return state.tap_depth_mm if state.tap_depth_mm is not None else policy.settings.tap_depth_mm


def orient(state: TraceState, descent: np.ndarray, norms: np.ndarray,
           reference_norm: float) -> tuple[TraceState, Frame, bool]:
    """Which end of the bootstrap line is over free space (the pins move less there): the outward normal,
    the measured levels, and whether the line's taps must be reversed to run outward."""
    inner, outer = end_means(norms)
    levels = Levels(free=min(inner, outer), pressing=max(inner, outer), reference=reference_norm)
    reverse = not outer < inner
    normal = -descent if reverse else descent
    return state.replace(levels=levels), Frame(state.origin, normal, state.theta), reverse


def first_localisation(state: TraceState, policy: Policy, frame: Frame) -> tuple[TraceState, Frame]:
    """After the bootstrap line's edge: the start's tangent, and the frame one step along it."""
    tangent = geo.left_normal(frame.normal)
    state = state.replace(tangent0=tangent, direction=tangent)
    point = state.edges[-1] + policy.settings.step_mm * tangent
    return state, Frame(point, frame.normal, state.theta)


def after_bootstrap(state: TraceState, policy: Policy) -> TraceState:
    for rule in policy.rules:
        state = rule.after_bootstrap(state)
    return state


# Algorithm 1 -------------------------------------------------------------------------------------------
def next_step(state: TraceState, policy: Policy) -> Explore | Stop:
    """Stop when back within one step of the start (or at the step limit, or when a rule says the edge is
    lost); else explore one step."""
    s = policy.settings
    if geo.loop_closed(state.edges, state.origin, s.step_mm, s.leave_start_steps):
        return Stop(f"back within one step of the start after {state.steps} steps", completed=True)
    if state.steps >= s.max_steps:
        return Stop(f"step limit reached: {state.steps} steps without returning to the start")
    lost = next((v for rule in policy.rules if (v := rule.before_step(state)) is not None), None)
    if lost is not None:
        return lost
    return explore(state.replace(steps=state.steps + 1), policy)


def after_start_edge(state: TraceState, policy: Policy, frame: Frame) -> Recentre | StartAgain | None:
    """After the bootstrap line's edge (``frame``: the line's): a rule may start the trace again beside it,
    or where it first started."""
    return next((v for rule in policy.rules if (v := rule.on_start_edge(state, frame)) is not None), None)


def start_learnt(state: TraceState) -> Stop | None:
    """Before the first localisation: stop, saying why, if the model learnt no line at the start (no
    line across it bracketed the edge, so there is nothing to predict with)."""
    if state.lines_added:
        return None
    return Stop(f"the model learnt no line at the start ({state.start.x_mm:.1f}, {state.start.y_mm:.1f}) mm: "
                "no line across it bracketed the edge (the sensor barely tells the object from free space "
                "there, or the start is not on the edge)")


def keep_start_line(state: TraceState, frame: Frame | None) -> TraceState:
    """The trace goes on from its start: keep the bootstrap line (None: not) so that a rule may still start
    again beside it after the first steps."""
    return state.replace(start_line=frame)


def line_taken(state: TraceState, step: int, contact: Contact) -> TraceState:
    """The model could not localise at ``step`` and a line was taken there, touching the object as
    ``contact`` says: the step's first line gives its first contact, any line that crossed the edge marks
    the step crossed."""
    if step not in state.line_steps:
        state = state.replace(line_steps=(*state.line_steps, step),
                              first_contacts=(*state.first_contacts, contact))
    if contact in (Contact.NONE, Contact.ALL) or step in state.crossed_steps:
        return state
    return state.replace(crossed_steps=(*state.crossed_steps, step))


def after_step(state: TraceState, policy: Policy) -> Recentre | None:
    """After a step: a rule may start the trace again beside its start (once: the start line is dropped)."""
    return next((v for rule in policy.rules if (v := rule.on_step(state)) is not None), None)


def centre_line(state: TraceState, positions_mm: np.ndarray, norms: np.ndarray) -> Centring:
    """Where a line across the edge is centred by its pin energy, between the bootstrap's free-space and
    pressing levels, or which way to move it."""
    assert state.levels is not None, "levels are measured at bootstrap"
    return centre_by_energy(positions_mm, norms, state.levels.free, state.levels.pressing)


def rough_aside(recentre: Recentre) -> Frame:
    """The first line beside the corner: parallel to the bootstrap line, the first aside along the tangent
    (where it crosses the edge gives the edge's rough direction)."""
    f = recentre.frame
    return Frame(f.point + recentre.asides_mm[0] * geo.left_normal(f.normal), f.normal, f.theta)


def rough_direction(recentre: Recentre, crossing_mm: float | None) -> np.ndarray:
    """The edge's rough direction: from the corner to where the first line beside it crossed the edge, or
    (it did not cross) a right-angled corner's, half-way between the tangent and the inward normal."""
    f = recentre.frame
    if crossing_mm is None:
        return geo.unit(geo.left_normal(f.normal) - f.normal)
    return geo.unit(rough_aside(recentre).point + crossing_mm * f.normal - f.point)


def across(recentre: Recentre, direction: np.ndarray, index: int) -> Frame:
    """The ``index``-th line across the edge: ``asides_mm[index]`` from the corner along its rough
    direction, at right angles to it (outward), the sensor as at the corner."""
    f = recentre.frame
    return Frame(f.point + recentre.asides_mm[index] * direction, geo.right_normal(direction), f.theta)


def start_beside_corner(recentre: Recentre, direction: np.ndarray,
                        crossings_mm: Sequence[float]) -> Pose | None:
    """The new start: on the straight edge through the corner, ``start_mm`` from it (None if the crossings
    are not on a line). Far lines may reach past the edge's other end, so the farthest is dropped, down to
    three, until the rest are straight: the longer the lines' span, the less each one's error
    turns the edge (a line's error moves the start by start_mm / span times as much). Failing that, one
    line may have misread the edge (a soft object pressed unevenly): the one farthest from the line
    through all of them is dropped, if three remain and they are straight."""
    asides, crossings = np.asarray(recentre.asides_mm[:len(crossings_mm)]), np.asarray(crossings_mm)
    n = len(crossings)
    found = edge_beside_corner(asides, crossings, recentre.straight_mm)
    while found is None and n > 3:
        n -= 1
        found = edge_beside_corner(asides[:n], crossings[:n], recentre.straight_mm)
    if found is None and len(crossings) > 3:
        keep = np.arange(len(crossings)) != int(np.argmax(crossing_line(asides, crossings)[2]))
        found = edge_beside_corner(asides[keep], crossings[keep], recentre.straight_mm)
    if found is None:
        return None
    slope, _ = found
    f = recentre.frame
    along = geo.unit(direction + slope * geo.right_normal(direction))
    return _pose(f.point + recentre.start_mm * along, f.theta)


def reread_start(recentre: Recentre, lines: Sequence[CornerLine], reference: np.ndarray) -> Pose | None:
    """The start beside the corner read again against ``reference``, a reference tap taken at the start
    found from ``lines`` (see rules.CornerStart), or None if there is nothing to read again with.

    The edge is pinned to the corner, so a reading's error in its direction moves the start. Each line's
    energy half-point errs by up to a millimetre on its own. A reference on the straight edge is matched
    sharply (as the bootstrap line matches its own) by the taps as far from the edge as it is, the same on
    every line, so the matches too run along the edge. The two directions are blended, each weighted by
    the inverse variance of its angle (its points' scatter about their line); None if some line does not
    bracket its match (the reference is not on the edge those lines cross)."""
    if not recentre.reread or len(lines) < 3:
        return None
    halves, matches = [], []
    for line in lines:
        order = np.argsort(line.positions_mm)
        found = locate_edge(line.taxels[order], line.positions_mm[order], reference)
        if not found.bracketed:
            return None
        halves.append(line.frame.point + line.crossing_mm * line.frame.normal)
        matches.append(line.frame.point + found.edge_mm * line.frame.normal)
    corner = recentre.frame.point
    blended = np.zeros(2)
    for points in (np.array(halves), np.array(matches)):
        along, sd_rad = geo.fit_line(points)
        if float(np.dot(points.mean(axis=0) - corner, along)) < 0:
            along = -along
        blended += along / max(sd_rad, 1e-6) ** 2
    return _pose(corner + recentre.start_mm * geo.unit(blended), recentre.frame.theta)


def restart(state: TraceState, policy: Policy, start: Pose) -> TraceState:
    """The state before a new reference tap at ``start``: everything learnt is dropped but the taps
    taken and the restarts made."""
    return begin(policy, start).replace(taps=state.taps, restarts=state.restarts + 1,
                                        first_start=state.first_start or state.start,
                                        tap_depth_mm=state.tap_depth_mm)


def tap_allowed(state: TraceState, policy: Policy) -> Stop | None:
    if state.taps >= policy.settings.max_taps:
        return Stop(f"tap limit reached: {state.taps} taps")
    return None


def step_attempts(policy: Policy) -> int:
    """How many times a step may be tried: once, plus one per turn toward the object a rule allows."""
    rule = policy.rule(TurnRecovery)
    return 1 + (rule.turns if isinstance(rule, TurnRecovery) else 0)


# Algorithm 2 -------------------------------------------------------------------------------------------
def explore(state: TraceState, policy: Policy) -> Explore:
    """One step beyond the last edge point, along the line through the last two (or a rule's curve)."""
    step = policy.settings.step_mm
    planned = next((p for rule in policy.rules if (p := rule.explore(state, step)) is not None), None)
    point, direction = planned or geo.extrapolate(state.edges[-2], state.edges[-1], step)
    return _along(state.replace(direction=direction), policy, point, direction)


def turned(state: TraceState, policy: Policy, attempt: int) -> Explore:
    """Half a step from the last edge point, the exploration direction turned toward the object."""
    rule = policy.rule(TurnRecovery)
    assert isinstance(rule, TurnRecovery), "only a turn-recovery rule turns a step"
    direction = geo.rotate(state.direction, rule.turn_rad(attempt))
    return _along(state, policy, state.edges[-1] + 0.5 * policy.settings.step_mm * direction, direction)


def _along(state: TraceState, policy: Policy, point: np.ndarray, direction: np.ndarray) -> Explore:
    """The frame at ``point`` facing out of ``direction``; the sensor turns with it (Algorithm 2), at
    most ``max_sensor_turn_deg`` per move, and is unwound by a whole turn before it would pass ±180°
    (a closed contour turns it a full turn; the arm limits the total, which winds the sensor's cable)."""
    theta = state.theta
    if policy.settings.turn_sensor:
        turn = geo.heading(direction) - geo.heading(state.tangent0)
        wanted = geo.unwrap_to(state.start.theta_rad + turn, state.theta)
        most = math.radians(policy.settings.max_sensor_turn_deg)
        theta = state.theta + float(np.clip(wanted - state.theta, -most, most))
    turns = turns_to_unwind(theta)
    theta += 2 * math.pi * turns
    state = state.replace(theta=theta)
    frame = Frame(np.asarray(point, dtype=float), geo.right_normal(direction), theta)
    return Explore(state, frame, turns)


# Algorithm 3 -------------------------------------------------------------------------------------------
def tolerance(policy: Policy, r_sd_mm: float) -> float:
    value = policy.settings.tolerance_mm
    for rule in policy.rules:
        value = rule.tolerance(r_sd_mm, value)
    return value


def tap_edge(policy: Policy, frame: Frame, reached: Pose, r_mm: float) -> np.ndarray:
    """Where one localisation tap puts the edge: where it was, less its predicted r along the normal (or
    where it was, if the settings do not refine the edge)."""
    return _xy(reached) - r_mm * frame.normal if policy.settings.refine_edge else _xy(reached)


def after_prediction(state: TraceState, policy: Policy, frame: Frame, reached: Pose, r_mm: float,
                     r_sd_mm: float, tap_norm: float, corrections: int, final: bool,
                     earlier: Sequence[np.ndarray] = ()) -> Correct | AcceptEdge | CollectLine | Turn:
    """Localisation: move by the predicted r and tap again (always once, then while it is out of
    tolerance, up to the settings' corrections); then accept the edge (the last tap's, or a rule's pool of
    it with the ``earlier`` taps' edges at this frame) or ask for a line."""
    s = policy.settings
    within = tolerance(policy, r_sd_mm)
    located = abs(r_mm) <= within
    if corrections == 0 or (not located and corrections < s.corrections):
        move = float(np.clip(r_mm, -s.max_move_mm, s.max_move_mm))
        return Correct(_pose(_xy(reached) - move * frame.normal, frame.theta))
    view = LocalisationView(state, tap_norm, located, final)
    for rule in policy.rules:
        verdict = rule.on_localised(view)
        if verdict is not None:
            return verdict
    if not located:
        return CollectLine()
    estimates = [*earlier, tap_edge(policy, frame, reached, r_mm)]
    pooled = (e for rule in policy.rules if (e := rule.edge(state, estimates, within)) is not None)
    return AcceptEdge(next(pooled, estimates[-1]), EdgeSource.PREDICTION)


def line_allowed(state: TraceState, policy: Policy, step: int) -> Stop | None:
    s = policy.settings
    if state.lines_offered >= s.max_lines:
        return Stop(f"line limit reached: {state.lines_offered} lines offered to the model by step {step} "
                    "(the model keeps failing: the edge is lost)")
    if state.model_taps + s.taps_per_line > s.max_model_taps:
        return Stop(f"model limit reached: another line would take the model past {s.max_model_taps} taps "
                    f"at step {step} (it has {state.model_taps}: the model keeps failing, the edge is lost)")
    return None


def line_poses(policy: Policy, frame: Frame, centre_mm: float) -> list[Pose]:
    s = policy.settings
    return [frame.pose(o) for o in geo.line_positions(s.taps_per_line, s.line_half_width_mm, centre_mm)]


def line_view(state: TraceState, policy: Policy, positions_mm: np.ndarray, taxels: np.ndarray,
              phase: Phase = Phase.LINE, attempt: int = 0) -> LineView:
    s = policy.settings
    return LineView(state, positions_mm, np.linalg.norm(taxels, axis=1), s.line_half_width_mm,
                    s.tolerance_mm, phase, attempt)


def start_energy(state: TraceState, view: LineView) -> TraceState:
    """The bootstrap line given to the model: keep where its pin energy crossed half way from free space
    to pressing, so that a later line's half-point can be read from it (rules.EnergyLabels)."""
    return state.replace(start_half_mm=centre_line(state, view.positions_mm, view.norms).centre_mm)


def line_edge(policy: Policy, view: LineView) -> float | None:
    """Where a line added at a step has its edge (mm along it) if a rule places it; None: the model does,
    by dissimilarity to the reference (the paper)."""
    return next((v for rule in policy.rules if (v := rule.line_edge(view)) is not None), None)


def line_contact(policy: Policy, view: LineView) -> Contact:
    """What a line touched, as the first rule that can tell says (unknown without one)."""
    found = (c for rule in policy.rules if (c := rule.contact(view)) is not None)
    return next(found, Contact.UNKNOWN)


def judge_line(policy: Policy, view: LineView) -> KeepOut | LabelLine | AddLine:
    """Before the model sees a line: keep it out, ask the model to label it first, or add it."""
    for rule in policy.rules:
        verdict = rule.on_line(view)
        if verdict is not None:
            return verdict
    return AddLine()


def judge_labels(policy: Policy, view: LineView, edge_mm: float, bracketed: bool, r_mm: np.ndarray,
                 predicted_r_mm: np.ndarray) -> Explained | AddLine:
    """After a dry-run labelling: the model already explains the line, or it is added."""
    for rule in policy.rules:
        verdict = rule.on_labels(view, edge_mm, bracketed, r_mm, predicted_r_mm)
        if verdict is not None:
            return verdict
    return AddLine()


def after_line(policy: Policy, outcome: LineOutcome, attempt: int, final: bool) -> AcceptEdge | Retake | Turn:
    """After a line: accept its edge (the paper), or a rule retakes it or turns the step."""
    for rule in policy.rules:
        verdict = rule.after_line(outcome, attempt, final)
        if verdict is not None:
            return verdict
    return AcceptEdge(outcome.edge_point, EdgeSource.LINE)


def positions_along(frame: Frame, commanded: Sequence[Pose], reached: Sequence[Pose]) -> np.ndarray:
    """Where each tap of a line was along its normal: the reached poses projected on it, or the commanded
    ones if robot noise made the reached ones out of order."""
    along = np.array([float(np.dot(_xy(p) - frame.point, frame.normal)) for p in reached])
    if np.all(np.diff(along) > 0):
        return along
    return np.array([float(np.dot(_xy(p) - frame.point, frame.normal)) for p in commanded])


def finite_prediction(r_mm: float, tap_index: int) -> Stop | None:
    if not math.isfinite(r_mm):
        return Stop(f"the model predicted a non-finite r at tap {tap_index}")
    return None


def _xy(pose: Pose) -> np.ndarray:
    return np.array([pose.x_mm, pose.y_mm], dtype=float)


def _pose(point: np.ndarray, theta: float) -> Pose:
    return Pose(x_mm=float(point[0]), y_mm=float(point[1]), theta_rad=float(theta))
