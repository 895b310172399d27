"""The decision core called directly: Algorithms 1–4 and each named rule as functions of a trace state
and an observation, with no simulator, no bus and no model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from edgetrace.services.coordinator import core
from edgetrace.services.coordinator import geometry as geo
from edgetrace.services.coordinator import rules as r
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
    Recentre,
    Retake,
    StartAgain,
    Stop,
    Turn,
)
from edgetrace.services.coordinator.centring import (
    Centring,
    centre_by_energy,
    edge_beside_corner,
    level_crossing,
)
from edgetrace.services.coordinator.presets import Policy, preset
from edgetrace.services.coordinator.settings import PolicySettings
from edgetrace.services.coordinator.trace import (
    Contact,
    CornerLine,
    EdgeSource,
    Frame,
    Levels,
    Phase,
    TraceState,
)
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.rig_messages import Pose

PAPER = preset("paper")
IMPROVED = preset("improved")
OUT = np.array([1.0, 0.0])  # outward normal of a frame whose exploration goes along +y


def _with_corner_start(**params: object) -> Policy:
    """The improved preset with its corner_start rule's parameters changed."""
    rules = tuple(dataclasses.replace(x, **params) if isinstance(x, r.CornerStart) else x  # type: ignore[arg-type]
                  for x in IMPROVED.rules)
    return Policy(IMPROVED.settings, rules, IMPROVED.preset)


REREAD = _with_corner_start(reread=True)
NO_REREAD = _with_corner_start(reread=False)
LEVELS = Levels(free=10.0, pressing=110.0, reference=60.0)


def _state(*edges: tuple[float, float], **changes: object) -> TraceState:
    state = TraceState.at(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0))
    for e in edges:
        state = state.with_edge(np.array(e, dtype=float))
    return state.replace(**{"levels": LEVELS, **changes})


def _frame(x: float = 0.0, y: float = 5.0) -> Frame:
    return Frame(np.array([x, y]), OUT, 0.0)


def _predicted(policy: Policy, r_mm: float, *, sd: float = 0.1, norm: float = 60.0, corrections: int = 1,
               final: bool = False, state: TraceState | None = None,
               earlier: tuple[np.ndarray, ...] = ()) -> object:
    reached = Pose(x_mm=1.0, y_mm=5.0, theta_rad=0.0)
    return core.after_prediction(state or _state((0, 0)), policy, _frame(), reached, r_mm, sd, norm,
                                 corrections, final, earlier)


def _outcome(edge_mm: float, *, bracketed: bool, contact: Contact = Contact.EDGE,
             centre: float = 0.0) -> LineOutcome:
    return LineOutcome(_frame(), edge_mm, bracketed, contact, centre, 10.0)


# Algorithm 1 and 2 ---------------------------------------------------------------------------------------
def test_the_trace_stops_completed_once_back_within_a_step_of_the_start() -> None:
    round_trip = _state((0, 0), (0, 20), (-20, 20), (-20, 0), (-3, 0), steps=4)
    action = core.next_step(round_trip, PAPER)
    assert isinstance(action, Stop) and action.completed and "4 steps" in action.reason


def test_the_trace_stops_uncompleted_at_the_step_limit() -> None:
    policy = PAPER.replace(max_steps=3)
    action = core.next_step(_state((0, 0), (0, 5), steps=3), policy)
    assert isinstance(action, Stop) and not action.completed and "step limit" in action.reason


def _missing(state: TraceState, contacts: dict[int, list[Contact]]) -> TraceState:
    """The state after lines were taken at some steps, each step's lines touching as listed."""
    for step, seen in contacts.items():
        for contact in seen:
            state = core.line_taken(state, step, contact)
    return state


def test_the_trace_stops_uncompleted_once_no_line_crossed_the_edge_at_four_of_ten_steps() -> None:
    none, onto, edge = [Contact.NONE, Contact.NONE], [Contact.ALL], [Contact.NONE, Contact.EDGE]
    three = _missing(_state((0, 0), (0, 5)), {3: none, 5: onto, 6: edge, 8: none})
    assert three.missed_steps(10) == (3, 5, 8)  # step 6's second line crossed the edge
    assert isinstance(core.next_step(three.replace(steps=9), IMPROVED), Explore)
    four = _missing(three, {9: [Contact.ALL, Contact.NONE]}).replace(steps=9)
    stop = core.next_step(four, IMPROVED)
    assert isinstance(stop, Stop) and not stop.completed
    assert "lost the edge" in stop.reason and "steps 3, 5, 8, 9" in stop.reason
    assert isinstance(core.next_step(four.replace(steps=13), IMPROVED), Explore)  # step 3 is 11 steps back
    assert isinstance(core.next_step(four, PAPER), Explore)  # the paper wanders on
    assert core.restart(four, IMPROVED, four.start).missed_steps(10) == ()  # a new start forgets them


def test_the_lost_edge_rule_refuses_counts_it_cannot_use() -> None:
    with pytest.raises(ConfigError, match="steps must be an int in"):
        r.LostEdge(steps=11, window=10)
    with pytest.raises(ConfigError, match="window must be"):
        r.LostEdge(steps=1, window=0)


def test_exploration_steps_along_the_line_through_the_last_two_edges_and_turns_the_sensor() -> None:
    action = core.next_step(_state((0, 0), (-5, 5), steps=1), PAPER)
    assert isinstance(action, Explore) and action.state.steps == 2
    step = 5.0 / math.sqrt(2)
    np.testing.assert_allclose(action.frame.point, [-5 - step, 5 + step])
    np.testing.assert_allclose(action.frame.normal, [math.sqrt(0.5), math.sqrt(0.5)])  # right of travel
    assert action.frame.theta == pytest.approx(math.pi / 4)  # 45° left of the start's +y
    assert action.state.theta == action.frame.theta


def test_arc_exploration_turns_the_step_as_the_last_one_turned_but_no_more_than_its_limit() -> None:
    state = _state((0, 0), (0, 5), (-1, 10))
    straight = core.explore(state, PAPER)
    arc = core.explore(state, Policy(PolicySettings(), (r.ArcExploration(max_turn_deg=30.0),)))
    sharp = core.explore(state, Policy(PolicySettings(), (r.ArcExploration(max_turn_deg=5.0),)))
    turn = math.atan2(1, 5)

    def heading(e: Explore) -> float:
        return math.atan2(*(e.state.direction[::-1]))

    assert heading(arc) - heading(straight) == pytest.approx(turn)
    assert heading(sharp) - heading(straight) == pytest.approx(math.radians(5.0))


def test_a_turned_retry_starts_half_a_step_from_the_last_edge_turned_toward_the_object() -> None:
    state = _state((0, 0), (0, 5), direction=np.array([0.0, 1.0]))
    turned = core.turned(state, IMPROVED, 0)
    np.testing.assert_allclose(turned.frame.point, [-2.5 / math.sqrt(2), 5 + 2.5 / math.sqrt(2)])
    assert core.step_attempts(IMPROVED) == 3 and core.step_attempts(PAPER) == 1


# Algorithm 3 -------------------------------------------------------------------------------------------
def test_the_first_prediction_always_moves_the_sensor_by_minus_r_clipped() -> None:
    small, large = _predicted(PAPER, 0.5, corrections=0), _predicted(PAPER, 40.0, corrections=0)
    assert isinstance(small, Correct) and small.pose.x_mm == pytest.approx(0.5)
    assert isinstance(large, Correct) and large.pose.x_mm == pytest.approx(1.0 - 15.0)


def test_a_second_prediction_within_tolerance_gives_the_refined_edge() -> None:
    action = _predicted(PAPER, 1.5)
    assert isinstance(action, AcceptEdge) and action.source is EdgeSource.PREDICTION
    np.testing.assert_allclose(action.point, [1.0 - 1.5, 5.0])


def test_pooled_taps_give_the_mean_of_the_last_taps_edges_the_paper_the_last_alone() -> None:
    earlier = (np.array([9.0, 9.0]), np.array([0.1, 5.2]))  # the first is beyond the pool of two
    pooling = Policy(PolicySettings(tolerance_mm=2.0), (r.PoolTaps(taps=2),))
    pooled = _predicted(pooling, 1.5, earlier=earlier)
    assert isinstance(pooled, AcceptEdge)
    np.testing.assert_allclose(pooled.point, [(0.1 - 0.5) / 2, 5.1])
    far = _predicted(pooling, 1.5, earlier=(np.array([2.0, 5.0]),))  # 2.5 mm from the last tap's edge
    assert isinstance(far, AcceptEdge)
    np.testing.assert_allclose(far.point, [1.0 - 1.5, 5.0])
    last = _predicted(PAPER, 1.5, earlier=earlier)
    assert isinstance(last, AcceptEdge)
    np.testing.assert_allclose(last.point, [1.0 - 1.5, 5.0])
    with pytest.raises(ConfigError, match="pool_taps: taps"):
        Policy.from_dict({"rules": [{"rule": "pool_taps", "taps": 1}]})


def test_pooling_waits_out_the_first_steps_a_corner_start_reads() -> None:
    earlier = (np.array([0.1, 5.2]),)
    waiting = Policy(PolicySettings(tolerance_mm=2.0), (r.PoolTaps(taps=2, from_step=7),))
    early = _predicted(waiting, 1.5, earlier=earlier, state=_state((0, 0), steps=6))
    assert isinstance(early, AcceptEdge)
    np.testing.assert_allclose(early.point, [1.0 - 1.5, 5.0])
    later = _predicted(waiting, 1.5, earlier=earlier, state=_state((0, 0), steps=7))
    assert isinstance(later, AcceptEdge)
    np.testing.assert_allclose(later.point, [(0.1 - 0.5) / 2, 5.1])
    with pytest.raises(ConfigError, match="pool_taps: from_step"):
        Policy.from_dict({"rules": [{"rule": "pool_taps", "from_step": -1}]})


def test_a_second_prediction_out_of_tolerance_asks_for_a_line_in_the_paper() -> None:
    assert isinstance(_predicted(PAPER, 2.5), CollectLine)


def test_improved_corrects_twice_and_its_tolerance_grows_with_the_uncertainty() -> None:
    assert isinstance(_predicted(IMPROVED, 2.5, corrections=1), Correct)
    assert isinstance(_predicted(IMPROVED, 2.5, sd=1.5, corrections=2), AcceptEdge)  # 2 × 1.5 mm
    assert isinstance(_predicted(IMPROVED, 2.5, sd=0.5, corrections=2), CollectLine)
    assert core.tolerance(IMPROVED, 2.0) == 4.0 and core.tolerance(PAPER, 3.0) == 2.0
    assert core.tolerance(IMPROVED, 30.0) == 5.0  # a model that knows nothing has not located the tap
    lost = _predicted(IMPROVED, 15.0, sd=30.0, corrections=2, norm=70.0)
    assert isinstance(lost, CollectLine)  # r at the end of the model's range is no localisation
    with pytest.raises(ConfigError, match="most_mm must be a positive number"):
        r.AdaptiveTolerance(most_mm=0.0)


def test_the_contact_gate_refuses_a_located_tap_that_touched_nothing() -> None:
    gate = Policy(PolicySettings(), (r.ContactGate(fraction=0.1),))
    assert isinstance(_predicted(gate, 0.5, norm=19.0), CollectLine)  # below 10 + 0.1 × 100
    assert isinstance(_predicted(gate, 0.5, norm=21.0), AcceptEdge)


def test_a_failed_localisation_that_only_grazes_turns_unless_it_is_the_last_try() -> None:
    grazing = 0.3 * (60.0 - 10.0) + 10.0  # below 0.45 of the way from free space to the reference
    assert isinstance(_predicted(IMPROVED, 5.0, norm=grazing, corrections=2), Turn)
    assert isinstance(_predicted(IMPROVED, 5.0, norm=grazing, corrections=2, final=True), CollectLine)
    assert isinstance(_predicted(IMPROVED, 5.0, norm=50.0, corrections=2), CollectLine)


def test_a_localisation_the_model_accepts_at_a_tap_that_only_grazes_turns_past_the_corner() -> None:
    grazing = 0.3 * (60.0 - 10.0) + 10.0  # touches (above the contact gate's 20) but only grazes
    rules = tuple(dataclasses.replace(x, located_grazing=True) if isinstance(x, r.TurnRecovery) else x
                  for x in IMPROVED.rules)
    located = Policy(IMPROVED.settings, rules, IMPROVED.preset)
    turn = _predicted(located, 0.2, norm=grazing)
    assert isinstance(turn, Turn) and "past a corner" in turn.reason
    assert isinstance(_predicted(located, 0.2, norm=grazing, final=True), AcceptEdge)  # the last try
    assert isinstance(_predicted(located, 0.2, norm=50.0), AcceptEdge)  # presses as an edge does
    assert isinstance(_predicted(IMPROVED, 0.2, norm=grazing), AcceptEdge)  # off in the default
    with pytest.raises(ConfigError, match="located_grazing"):
        r.TurnRecovery(located_grazing="yes")  # type: ignore[arg-type]


# lines -------------------------------------------------------------------------------------------------
def _view(norms: list[float], policy: Policy = IMPROVED, attempt: int = 0, **state: object) -> object:
    positions = np.linspace(-10, 10, len(norms))
    taxels = np.array([[n, 0.0] for n in norms])
    return core.line_view(_state((0, 0), **state), policy, positions, taxels, attempt=attempt)


def test_the_paper_gives_every_line_to_the_model() -> None:
    view = _view([1.0, 1.0, 1.0], PAPER)
    assert isinstance(core.judge_line(PAPER, view), AddLine)
    assert core.line_contact(PAPER, view) is Contact.UNKNOWN


def test_the_contact_gate_keeps_lines_that_do_not_cross_the_edge_out_of_the_model() -> None:
    none, pressing = _view([12.0, 15.0, 18.0]), _view([40.0, 60.0, 90.0])
    kept_none, kept_all = core.judge_line(IMPROVED, none), core.judge_line(IMPROVED, pressing)
    assert isinstance(kept_none, KeepOut) and kept_none.contact is Contact.NONE and kept_none.edge_mm == -10
    assert isinstance(kept_all, KeepOut) and kept_all.contact is Contact.ALL and kept_all.edge_mm == 10
    assert core.line_contact(IMPROVED, _view([90.0, 50.0, 12.0])) is Contact.EDGE


def test_a_line_that_touches_at_every_tap_but_crosses_the_reference_level_places_the_edge_there() -> None:
    # a line at a grazing angle to a rounded edge: every tap touches (coverage > 0.025, norm > 20), yet its
    # pin energy falls from pressing through the reference tap's level (LEVELS: 0.29) toward free space
    positions = np.linspace(-10, 10, 21)
    coverage = 1.0 / (1.0 + np.exp((positions - 2.0) / 3.0))
    norms = np.sqrt(100.0 + coverage * 12000.0)
    view = core.line_view(_state((0, 0)), IMPROVED, positions, np.stack([norms, 0 * norms], axis=1))
    kept = core.judge_line(IMPROVED, view)
    ref = LEVELS.coverage(LEVELS.reference)
    assert isinstance(kept, KeepOut) and kept.contact is Contact.ALL
    assert kept.edge_mm == pytest.approx(2.0 + 3.0 * math.log(1.0 / ref - 1.0), abs=0.05)  # not the end, 10
    assert level_crossing(positions, norms, 10.0, 110.0, ref) == pytest.approx(kept.edge_mm)
    assert level_crossing(positions, norms, 10.0, 110.0, 0.03) is None  # its outer end covers more
    assert level_crossing(positions[::-1], norms, 10.0, 110.0, ref) is None  # the object at the outer end


def test_a_line_whose_inner_end_never_pressed_the_object_does_not_cross_the_edge() -> None:
    # free at 10, pressing at 110 (pin energy 100 … 12100); a tap touches above 20
    noise = [12.0, 24.0, 15.0, 22.0, 11.0, 13.0, 25.0, 12.0]  # touching by noise alone
    assert core.line_contact(IMPROVED, _view(noise)) is Contact.NONE
    kept = core.judge_line(IMPROVED, _view(noise))
    assert isinstance(kept, KeepOut) and kept.contact is Contact.NONE
    backwards = [12.0, 14.0, 13.0, 30.0, 60.0, 90.0, 100.0, 105.0]  # the object at the outer end
    assert core.line_contact(IMPROVED, _view(backwards)) is Contact.NONE
    crossing = [105.0, 100.0, 90.0, 80.0, 50.0, 20.0, 12.0, 11.0]
    assert core.line_contact(IMPROVED, _view(crossing)) is Contact.EDGE
    lenient = Policy(PolicySettings(), (r.ContactGate(fraction=0.1),))  # inner_coverage 0: any touch
    assert core.line_contact(lenient, _view(noise)) is Contact.EDGE


def test_skip_explained_asks_the_model_only_once_it_has_learnt_a_line() -> None:
    crossing = [90.0, 50.0, 12.0]
    assert isinstance(core.judge_line(IMPROVED, _view(crossing)), AddLine)
    ask = core.judge_line(IMPROVED, _view(crossing, lines_added=1))
    assert isinstance(ask, LabelLine) and ask.predict_within_mm == 5.0


def test_a_line_whose_labels_the_model_predicts_within_tolerance_is_explained() -> None:
    view = _view([90.0, 80.0, 50.0, 20.0, 12.0], lines_added=1)
    labels = np.array([-10.0, -5.0, 0.0, 5.0, 10.0])
    close = np.array([np.nan, -4.0, 0.5, 6.9, np.nan])
    far = np.array([np.nan, -4.0, 0.5, 7.1, np.nan])
    explained = core.judge_labels(IMPROVED, view, 0.3, True, labels, close)
    assert isinstance(explained, Explained) and explained.edge_mm == 0.3
    assert isinstance(core.judge_labels(IMPROVED, view, 0.3, True, labels, far), AddLine)
    assert isinstance(core.judge_labels(IMPROVED, view, 0.3, False, labels, close), AddLine)
    assert isinstance(core.judge_labels(PAPER, view, 0.3, True, labels, close), AddLine)


def test_the_paper_accepts_a_lines_edge_bracketed_or_not() -> None:
    action = core.after_line(PAPER, _outcome(9.5, bracketed=False), 0, False)
    assert isinstance(action, AcceptEdge) and action.source is EdgeSource.LINE
    np.testing.assert_allclose(action.point, [9.5, 5.0])


def test_an_unbracketed_line_is_retaken_toward_the_edge_until_its_retakes_are_used() -> None:
    outward = core.after_line(IMPROVED, _outcome(9.5, bracketed=False), 0, False)
    pressing = core.after_line(IMPROVED, _outcome(10.0, bracketed=False, contact=Contact.ALL), 1, False)
    assert isinstance(outward, Retake) and outward.centre_mm == 10.0
    assert isinstance(pressing, Retake) and pressing.centre_mm == 10.0
    assert isinstance(core.after_line(IMPROVED, _outcome(9.5, bracketed=False), 2, False), AcceptEdge)


def test_a_retake_that_would_go_back_to_an_earlier_line_goes_half_way_to_it() -> None:
    # the first line (at 0) lay outside the edge, its retake (at -10) pressed the object all along: the
    # edge is between them, so the next line is centred at -5, not at 0 again
    at_seven = _outcome(-10.0, bracketed=False, contact=Contact.ALL, centre=-10.0)
    pressing = dataclasses.replace(at_seven, step=7)
    retake = core.after_line(IMPROVED, dataclasses.replace(pressing, tried_mm=(0.0,)), 1, False)
    assert isinstance(retake, Retake) and retake.centre_mm == -5.0
    behind = dataclasses.replace(pressing, tried_mm=(-20.0,))  # the earlier line lies the other way
    onward = core.after_line(IMPROVED, behind, 1, False)
    assert isinstance(onward, Retake) and onward.centre_mm == 0.0
    early = dataclasses.replace(pressing, tried_mm=(0.0,), step=6)  # corner_start reads the first steps
    back = core.after_line(IMPROVED, early, 1, False)
    assert isinstance(back, Retake) and back.centre_mm == 0.0
    never = Policy(PolicySettings(), (r.RetakeUnbracketed(times=2),))  # halve_from -1: the rule's default
    again = core.after_line(never, dataclasses.replace(pressing, tried_mm=(0.0,)), 1, False)
    assert isinstance(again, Retake) and again.centre_mm == 0.0
    with pytest.raises(ConfigError, match="halve_from"):
        r.RetakeUnbracketed(halve_from=-2)


def test_a_line_that_touched_nothing_turns_the_step_before_any_retake() -> None:
    blind = _outcome(-10.0, bracketed=False, contact=Contact.NONE)
    assert isinstance(core.after_line(IMPROVED, blind, 0, False), Turn)
    assert isinstance(core.after_line(IMPROVED, blind, 0, True), AcceptEdge)
    inward = core.after_line(Policy(PolicySettings(), (r.RetakeUnbracketed(times=1),)), blind, 0, False)
    assert isinstance(inward, Retake) and inward.centre_mm == -10.0


def test_the_line_limit_and_the_tap_limit_stop_the_run() -> None:
    policy = PAPER.replace(max_lines=2, max_taps=10)
    assert core.line_allowed(_state((0, 0), lines_offered=1), policy, 3) is None
    stop = core.line_allowed(_state((0, 0), lines_offered=2), policy, 3)
    assert isinstance(stop, Stop) and "line limit" in stop.reason and not stop.completed
    assert isinstance(core.tap_allowed(_state(taps=10), policy), Stop)


def test_the_model_limit_stops_before_a_line_would_grow_the_model_past_it() -> None:
    policy = PAPER.replace(max_model_taps=64)
    assert core.line_allowed(_state((0, 0), model_taps=43), policy, 3) is None
    stop = core.line_allowed(_state((0, 0), model_taps=44), policy, 3)
    assert isinstance(stop, Stop) and "model limit" in stop.reason and "64 taps" in stop.reason


# Algorithm 4 -------------------------------------------------------------------------------------------
def test_the_bootstrap_line_runs_down_the_dissimilarity_gradient_of_the_triangle() -> None:
    state = _state()
    corners = core.triangle(state, PAPER)
    assert [(p.x_mm, p.y_mm) for p in corners] == [(-3.0, 0.0), (-2.0, 0.0), (-3.0, 1.0)]
    reference = np.zeros(2)
    taxels = [np.array([4.0, 0.0]), np.array([3.0, 0.0]), np.array([4.0, 0.0])]  # falls along +x
    descent, poses = core.bootstrap_line(state, PAPER, reference, taxels)
    np.testing.assert_allclose(descent, [1.0, 0.0])
    assert len(poses) == 21 and poses[0].x_mm == -10.0 and poses[-1].x_mm == 10.0


def test_a_bootstrap_line_that_barely_felt_the_object_is_crossed_then_the_run_gives_up() -> None:
    feel = Policy(PolicySettings(), (r.FeelCheck(cross_below=8.0, give_up=3.0),))
    weak = Levels(free=10.0, pressing=20.0, reference=15.0)
    faint = Levels(free=10.0, pressing=12.0, reference=11.0)
    assert LEVELS.contrast(2.0) == 50.0 and core.after_bootstrap_line(feel, LEVELS, 2.0, 0) is None
    assert isinstance(core.after_bootstrap_line(feel, weak, 2.0, 0), CrossLine)  # 5 σn: cross it
    assert core.after_bootstrap_line(feel, weak, 2.0, 1) is None  # the better line felt 5 σn: go on
    stop = core.after_bootstrap_line(feel, faint, 2.0, 1)
    assert isinstance(stop, Stop) and "barely feels" in stop.reason and not stop.completed
    assert core.after_bootstrap_line(PAPER, faint, 2.0, 0) is None  # the paper always goes on
    assert core.after_bootstrap_line(feel, faint, None, 0) is None  # no measured noise, no verdict


def test_a_start_felt_faintly_is_tapped_deeper_once_it_stands_or_at_once_before_the_run_gives_up() -> None:
    deep = Policy(PolicySettings(), (r.FeelCheck(cross_below=8.0, give_up=3.0, deepen_below=12.0,
                                                 deeper_mm=7.0),))
    state = _state()
    middling = Levels(free=10.0, pressing=30.0, reference=20.0)  # 10 σn at σn = 2: no cross, but deepen
    weak = Levels(free=10.0, pressing=20.0, reference=15.0)  # 5 σn: cross first
    faint = Levels(free=10.0, pressing=12.0, reference=11.0)  # 1 σn
    assert core.after_bootstrap_line(deep, middling, 2.0, 0, state) is None  # judged first, deepened after
    verdict = core.start_settled(state.replace(levels=middling), deep, 2.0)
    assert isinstance(verdict, Deepen) and verdict.depth_mm == 7.0 and "10.0 σn" in verdict.reason
    assert isinstance(core.after_bootstrap_line(deep, weak, 2.0, 0, state), CrossLine)
    assert isinstance(core.after_bootstrap_line(deep, faint, 2.0, 1, state), Deepen)  # before giving up
    assert core.start_settled(state, deep, 2.0) is None  # 50 σn: as it was
    assert core.start_settled(state.replace(levels=middling), deep, None) is None  # no measured noise
    assert core.start_settled(state.replace(levels=middling), PAPER, 2.0) is None
    deeper = core.deepen(state.replace(taps=40, restarts=1, first_start=state.start), deep, 7.0, True)
    assert deeper.tap_depth_mm == 7.0 and deeper.taps == 40 and deeper.restarts == 1
    assert deeper.first_start == state.start and deeper.levels is None and not deeper.edges
    assert deeper.start_judged and not core.deepen(state, deep, 7.0, False).start_judged
    assert core.tap_depth(deeper, deep) == 7.0 and core.tap_depth(state, deep) is None
    moved = core.restart(deeper, deep, Pose(x_mm=1.0, y_mm=2.0, theta_rad=0.0))
    assert moved.tap_depth_mm == 7.0 and not moved.start_judged  # a new start is judged where it is
    assert core.start_settled(deeper.replace(levels=middling), deep, 2.0) is None  # once a run
    stop = core.after_bootstrap_line(deep, faint, 2.0, 1, deeper)
    assert isinstance(stop, Stop) and "barely feels" in stop.reason
    set_deep = deep.replace(tap_depth_mm=8.0)  # the taps already press deeper than the rule would
    assert core.start_settled(state.replace(levels=middling), set_deep, 2.0) is None
    assert isinstance(core.after_bootstrap_line(set_deep, faint, 2.0, 1, state), Stop)
    assert core.tap_depth(state, set_deep) == 8.0
    with pytest.raises(ConfigError, match="deeper_mm"):
        r.FeelCheck(deepen_below=12.0, deeper_mm=12.0)


def test_a_start_judged_at_the_usual_depth_is_not_judged_again_once_its_taps_are_deeper() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.2)
    corner = Levels(free=10.0, pressing=110.0, reference=60.0)  # covers 0.29: a corner, by its level
    on_object = Levels(free=10.0, pressing=110.0, reference=100.0)  # covers 0.83
    first = Pose(x_mm=3.0, y_mm=-4.0, theta_rad=0.2)
    judged = core.deepen(_state(), IMPROVED, 7.0, True).replace(levels=corner)
    assert core.after_start_edge(judged, IMPROVED, line) is None
    assert isinstance(core.after_start_edge(judged.replace(start_judged=False), IMPROVED, line), Recentre)
    beside = core.restart(TraceState.at(first), IMPROVED, Pose(x_mm=-6.0, y_mm=14.0, theta_rad=0.2))
    deeper = core.deepen(beside, IMPROVED, 7.0, True).replace(levels=on_object, lines_added=1)
    assert core.after_start_edge(deeper, IMPROVED, line) is None
    empty = core.after_start_edge(deeper.replace(lines_added=0), IMPROVED, line)
    assert isinstance(empty, StartAgain) and empty.start == first  # learnt nothing: still goes back


def test_a_start_whose_reference_covered_little_is_recentred_once_beside_it() -> None:
    corner = Levels(free=10.0, pressing=110.0, reference=60.0)  # energy coverage (60² − 10²) / … = 0.29
    straight = Levels(free=10.0, pressing=110.0, reference=78.0)  # 0.50
    assert corner.coverage(corner.reference) == pytest.approx(3500 / 12000)
    assert straight.coverage(straight.reference) == pytest.approx(0.5, abs=0.01)
    line = Frame(np.array([0.0, 0.0]), OUT, 0.2)  # the bootstrap line: outward +x, the trace goes +y
    recentre = core.after_start_edge(_state(levels=corner), IMPROVED, line)
    assert isinstance(recentre, Recentre) and "corner" in recentre.reason
    assert recentre.asides_mm == (10.0, 15.0, 20.0, 25.0)
    first = core.rough_aside(recentre)
    assert np.allclose(first.point, [0.0, 10.0]) and np.allclose(first.normal, OUT) and first.theta == 0.2
    assert core.after_start_edge(_state(levels=corner, restarts=1), IMPROVED, line) is None  # once only
    assert core.after_start_edge(_state(levels=straight), IMPROVED, line) is None
    assert core.after_start_edge(_state(levels=corner), PAPER, line) is None  # the paper never restarts


def test_a_start_beside_a_corner_that_is_on_the_object_goes_back_to_the_first_start() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.2)
    first = Pose(x_mm=3.0, y_mm=-4.0, theta_rad=0.2)
    beside = core.restart(TraceState.at(first), IMPROVED, Pose(x_mm=-6.0, y_mm=14.0, theta_rad=0.2))
    assert beside.restarts == 1 and beside.first_start == first and beside.start.y_mm == 14.0
    beside = beside.replace(lines_added=1)
    on_object = Levels(free=10.0, pressing=110.0, reference=100.0)  # covers 0.83
    back = core.after_start_edge(beside.replace(levels=on_object), IMPROVED, line)
    assert isinstance(back, StartAgain) and back.start == first and "on the object" in back.reason
    straight = Levels(free=10.0, pressing=110.0, reference=78.0)
    assert core.after_start_edge(beside.replace(levels=straight), IMPROVED, line) is None
    again = core.restart(beside, IMPROVED, back.start)
    assert again.restarts == 2 and again.first_start == first  # the first start is kept, not the last
    assert core.after_start_edge(again.replace(levels=on_object), IMPROVED, line) is None  # once only
    assert core.after_start_edge(beside.replace(levels=on_object), PAPER, line) is None


def test_a_start_beside_a_corner_whose_lines_taught_the_model_nothing_goes_back_to_the_first_start() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.2)
    first = Pose(x_mm=3.0, y_mm=-4.0, theta_rad=0.2)
    straight = Levels(free=10.0, pressing=110.0, reference=78.0)  # an edge's level, yet no line was added
    beside = core.restart(TraceState.at(first), IMPROVED, Pose(x_mm=-6.0, y_mm=14.0, theta_rad=0.2))
    back = core.after_start_edge(beside.replace(levels=straight), IMPROVED, line)
    assert isinstance(back, StartAgain) and back.start == first and "learnt nothing" in back.reason
    assert core.after_start_edge(beside.replace(levels=straight, lines_added=1), IMPROVED, line) is None
    again = core.restart(beside, IMPROVED, first).replace(levels=straight)
    assert core.after_start_edge(again, IMPROVED, line) is None  # once only: then the core stops the run
    stop = core.start_learnt(again)
    assert isinstance(stop, Stop) and not stop.completed and "learnt no line at the start" in stop.reason
    assert "(3.0, -4.0) mm" in stop.reason
    assert core.start_learnt(again.replace(lines_added=1)) is None


def test_a_start_whose_first_steps_needed_lines_is_recentred_beside_it_once() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.2)
    straight = Levels(free=10.0, pressing=110.0, reference=78.0)  # covers 0.5: not a corner by its level
    kept = core.keep_start_line(_state(levels=straight), line)
    assert kept.start_line is line and core.after_start_edge(kept, IMPROVED, line) is None
    once = core.line_taken(core.line_taken(kept, 2, Contact.NONE), 2, Contact.EDGE)  # one step missed
    assert once.line_steps == (2,) and once.first_contacts == (Contact.NONE,)
    assert core.after_step(once.replace(steps=2), IMPROVED) is None
    onto = core.line_taken(core.line_taken(kept, 2, Contact.ALL), 4, Contact.EDGE).replace(steps=4)
    assert onto.line_steps == (2, 4) and core.after_step(onto, IMPROVED) is None  # stepped onto the object
    at_edge = core.line_taken(core.line_taken(kept, 2, Contact.EDGE), 4, Contact.EDGE).replace(steps=4)
    assert isinstance(core.after_step(at_edge, IMPROVED), Recentre)  # taps at the edge, the model lost
    twice = core.line_taken(once, 5, Contact.ALL).replace(steps=5)  # onto the object, beside a tap outside
    late = core.after_step(twice, IMPROVED)
    assert isinstance(late, Recentre) and "lines at 2 of the first 6 steps" in late.reason
    assert late.frame is line and late.asides_mm == (10.0, 15.0, 20.0, 25.0)
    assert core.after_step(twice.replace(steps=7), IMPROVED) is None  # too late to tell
    assert core.after_step(twice.replace(restarts=1), IMPROVED) is None  # once only
    assert core.after_step(core.keep_start_line(twice, None), IMPROVED) is None  # a recentre was tried
    assert core.after_step(twice, PAPER) is None  # the paper never restarts


def test_the_edge_beside_a_corner_is_found_whatever_the_sensors_bias() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.0)  # the corner at the origin, its bisector along +x
    recentre = core.after_start_edge(_state(levels=Levels(10.0, 110.0, 60.0)), IMPROVED, line)
    assert isinstance(recentre, Recentre)
    # a right-angled corner: the edge leaves it along (−1, 1)/√2; the rough line (along +x at y = 10)
    # read it 2 mm outward of its true crossing at (−10, 10), so the rough direction is off
    rough = core.rough_direction(recentre, -10.0 + 2.0)
    assert np.allclose(rough, np.array([-8.0, 10.0]) / math.hypot(8.0, 10.0))
    assert np.allclose(core.rough_direction(recentre, None), np.array([-1.0, 1.0]) / math.sqrt(2.0))
    true = np.array([-1.0, 1.0]) / math.sqrt(2.0)
    crossings = []
    for i in range(4):  # each line at right angles to the rough direction reads the edge 1.5 mm outward
        f = core.across(recentre, rough, i)
        along = f.point @ true  # the line meets the edge where (point + c·normal)·edge normal = 0
        normal_of_edge = np.array([1.0, 1.0]) / math.sqrt(2.0)
        c = -(f.point @ normal_of_edge) / (f.normal @ normal_of_edge)
        crossings.append(c + 1.5 / (f.normal @ normal_of_edge))
        assert along > 0
    start = core.start_beside_corner(recentre, rough, crossings)
    assert start is not None
    assert abs(start.x_mm + start.y_mm) < 1e-9  # on the true edge, start_mm from the corner
    assert math.hypot(start.x_mm, start.y_mm) == pytest.approx(recentre.start_mm)
    past_the_end = [*crossings[:3], crossings[3] + 4.0]  # the farthest line met the next edge: dropped
    beyond = core.start_beside_corner(recentre, rough, past_the_end)
    assert beyond is not None and np.allclose([beyond.x_mm, beyond.y_mm], [start.x_mm, start.y_mm])
    assert core.start_beside_corner(recentre, rough, crossings[:3]) is not None  # the fourth never crossed
    misread = [crossings[0], crossings[1] - 3.0, crossings[2], crossings[3]]  # one 3 mm off the line
    dropped = core.start_beside_corner(recentre, rough, misread)  # is dropped: the other three are straight
    assert dropped is not None and np.allclose([dropped.x_mm, dropped.y_mm], [start.x_mm, start.y_mm])
    assert core.start_beside_corner(recentre, rough, misread[:3]) is None  # no fourth to spare
    bent = [crossings[0], crossings[1] - 3.0, crossings[2] + 3.0, crossings[3]]  # two off: not a line
    assert core.start_beside_corner(recentre, rough, bent) is None
    assert edge_beside_corner(np.array([5.0, 9.0]), np.array([1.0, 1.0]), 1.0) == pytest.approx((0.0, 1.0))


def _taxels_at(offsets_mm: np.ndarray) -> np.ndarray:
    """A sensor's taxels as a smooth, one-to-one function of a tap's signed distance from a straight edge."""
    centres, widths = np.linspace(-8.0, 8.0, 12), np.linspace(2.0, 5.0, 12)
    return 10.0 * np.tanh((np.asarray(offsets_mm)[:, None] - centres) / widths)


def test_the_start_beside_a_corner_is_read_again_by_whichever_reading_scatters_less() -> None:
    line = Frame(np.array([0.0, 0.0]), OUT, 0.0)  # the corner at the origin, its bisector along +x
    recentre = core.after_start_edge(_state(levels=Levels(10.0, 110.0, 60.0)), REREAD, line)
    assert isinstance(recentre, Recentre) and recentre.reread
    outward = np.array([1.0, 1.0]) / math.sqrt(2.0)  # a right-angled corner: the edge runs along (−1, 1)
    rough = geo.unit(np.array([-1.0, 1.0]) + 0.08 * outward)
    start = 1.2  # the first start, found from the energy half-points, 1.2 mm outside the edge
    reference = _taxels_at(np.array([start]))[0]

    def beside(halves_mm: list[float], matches_mm: list[float]) -> list[CornerLine]:
        """Lines whose energy half-points err by ``halves_mm`` and whose taps look as if they erred by
        ``matches_mm`` too (a sensor whose taps scatter), across the edge."""
        lines = []
        for i, (half, match) in enumerate(zip(halves_mm, matches_mm, strict=True)):
            f = core.across(recentre, rough, i)
            positions = np.linspace(-10.0, 10.0, 21)
            offsets = (f.point + positions[:, None] * f.normal) @ outward
            crossing = -float(f.point @ outward) / float(f.normal @ outward) + half
            lines.append(CornerLine(f, positions, _taxels_at(offsets - match), crossing))
        return lines

    def off_edge(pose: Pose | None) -> float:
        assert pose is not None and math.hypot(pose.x_mm, pose.y_mm) == pytest.approx(recentre.start_mm)
        return float(np.array([pose.x_mm, pose.y_mm]) @ outward)

    turned, level = [0.0, 0.9, 0.1, 1.2], [0.02, -0.02, 0.02, -0.02]  # the half-points scatter and turn
    assert abs(off_edge(core.reread_start(recentre, beside(turned, level), reference))) < 0.15
    scattered, straight = [0.9, -0.8, 0.7, -0.9], [0.0, 0.01, 0.0, 0.01]  # the matches scatter more
    assert abs(off_edge(core.reread_start(recentre, beside(straight, scattered), reference))) < 0.15
    off_the_lines = _taxels_at(np.array([12.0]))[0]  # matched only at a line's end: not on that edge
    assert core.reread_start(recentre, beside(turned, level), off_the_lines) is None
    assert core.reread_start(recentre, beside(turned, level)[:2], reference) is None  # too few to fit
    plain = core.after_start_edge(_state(levels=Levels(10.0, 110.0, 60.0)), NO_REREAD, line)
    assert isinstance(plain, Recentre) and core.reread_start(plain, beside(turned, level), reference) is None


def test_reading_the_start_again_is_a_yes_or_no() -> None:
    with pytest.raises(ConfigError, match="reread"):
        r.CornerStart(reread="yes")  # type: ignore[arg-type]
    assert r.rule_from_dict(r.CornerStart(reread=True).as_dict()) == r.CornerStart(reread=True)


def test_a_restart_keeps_only_the_taps_taken_and_counts_itself() -> None:
    old = _state((0, 0), (0, 5), steps=3, taps=40, lines_added=2, model_taps=43)
    new = core.restart(old, IMPROVED, Pose(x_mm=2.0, y_mm=14.0, theta_rad=0.3))
    assert new.edges == () and new.steps == 0 and new.lines_added == 0 and new.model_taps == 0
    assert new.taps == 40 and new.restarts == 1 and new.levels is None
    assert np.allclose(new.origin, [2.0, 14.0]) and new.theta == 0.3


def test_a_line_is_centred_where_its_pin_energy_is_half_way_from_free_to_pressing() -> None:
    positions = np.linspace(-10.0, 10.0, 21)
    coverage = np.clip(0.5 - (positions - 1.3) / 8.0, 0.0, 1.0)  # half covered 1.3 mm out
    norms = np.sqrt(25.0 + 400.0 * coverage)  # noise energy 25 everywhere, signal 400 when pressing
    free, pressing = 5.0, math.sqrt(425.0)  # the bootstrap's levels
    assert centre_by_energy(positions, norms, free, pressing).centre_mm == pytest.approx(1.3, abs=0.05)
    state = _state(levels=Levels(free=free, pressing=pressing, reference=10.0))
    assert core.centre_line(state, positions, norms).centre_mm == pytest.approx(1.3, abs=0.05)
    inside = np.sqrt(25.0 + 400.0 * np.clip(coverage + 0.7, 0.0, 1.0))  # never reaches free space
    assert centre_by_energy(positions, inside, free, pressing) == Centring(None, +1)
    outside = np.full(21, 5.2)  # touched nothing
    assert centre_by_energy(positions, outside, free, pressing) == Centring(None, -1)


def test_orient_points_the_line_outward_and_measures_the_levels() -> None:
    state, descent = _state(), np.array([1.0, 0.0])
    inward_first = np.array([100.0, 90, 50, 12, 10, 10, 10, 10])
    oriented, frame, reverse = core.orient(state, descent, inward_first, 55.0)
    assert not reverse and np.allclose(frame.normal, descent)
    assert oriented.levels == Levels(free=10.0, pressing=95.0, reference=55.0)
    _, flipped, reverse = core.orient(state, descent, inward_first[::-1].copy(), 55.0)
    assert reverse and np.allclose(flipped.normal, -descent)


def test_realign_start_takes_the_tangent_from_the_first_two_edges() -> None:
    state = _state((0, 0), (3, 4))
    assert np.allclose(core.after_bootstrap(state, IMPROVED).tangent0, [0.6, 0.8])
    assert np.allclose(core.after_bootstrap(state, PAPER).tangent0, [0.0, 1.0])


# presets -----------------------------------------------------------------------------------------------
def test_the_paper_preset_is_the_default_settings_with_no_rules() -> None:
    assert PAPER.rules == () and PAPER.settings == PolicySettings()
    assert [rule.name for rule in IMPROVED.rules] == [
        "measure_noise", "feel_check", "corner_start", "contact_gate", "turn_recovery", "retake_unbracketed",
        "energy_labels", "skip_explained", "arc_exploration", "realign_start", "adaptive_tolerance",
        "lost_edge"]


def test_a_policy_survives_its_record_and_names_what_is_wrong() -> None:
    changed = IMPROVED.replace(step_mm=10.0)
    assert Policy.from_dict(changed.as_dict()) == changed
    assert Policy.from_dict({"preset": "improved", "taps_per_line": 11}).rules == IMPROVED.rules
    with pytest.raises(ConfigError, match="rule must be one of"):
        Policy.from_dict({"rules": [{"rule": "teleport"}]})
    with pytest.raises(ConfigError, match="contact_gate: fraction"):
        Policy.from_dict({"rules": [{"rule": "contact_gate", "fraction": 2.0}]})
    with pytest.raises(ConfigError, match="unknown parameters"):
        Policy.from_dict({"rules": [{"rule": "contact_gate", "level": 2.0}]})
    with pytest.raises(ConfigError, match="preset must be one of"):
        preset("fast")


def test_a_new_policy_is_composed_from_rules_without_touching_the_core() -> None:
    cautious = Policy(PolicySettings(tolerance_mm=1.0), (r.AdaptiveTolerance(sd=4.0), r.ContactGate(0.5)),
                      "cautious")
    assert core.tolerance(cautious, 0.5) == 2.0
    assert isinstance(_predicted(cautious, 1.5, sd=0.5, norm=70.0), AcceptEdge)
    assert isinstance(_predicted(cautious, 1.5, sd=0.5, norm=50.0), CollectLine)  # below 10 + 0.5 × 100


def test_the_sensor_is_unwound_a_whole_turn_before_it_would_pass_half_a_turn() -> None:
    # the sensor is at 175° from the start's; the last two edges head 185° from the start's +y
    heading = math.radians(90.0 + 185.0)
    almost = _state((0, 0), (math.cos(heading), math.sin(heading)), theta=math.radians(175.0))
    action = core.next_step(almost, PAPER)
    assert isinstance(action, Explore) and action.unwind_turns == -1
    assert math.degrees(action.frame.theta) == pytest.approx(-175.0)
    assert action.state.theta == action.frame.theta
    calm = core.next_step(_state((0, 0), (-5, 5), steps=1), PAPER)
    assert isinstance(calm, Explore) and calm.unwind_turns == 0


def test_the_sensor_turns_at_most_its_limit_between_two_moves() -> None:
    hairpin = _state((0, 0), (0, 5), (1, 0))  # the last step went back down: a 180° turn
    action = core.explore(hairpin, PAPER)
    assert math.degrees(action.frame.theta - hairpin.theta) == pytest.approx(-85.0)


def test_measure_noise_takes_the_reference_pose_again_and_pools_the_scatter() -> None:
    rng = np.random.default_rng(4)
    truth = rng.normal(size=254) * 5
    taps = [truth + rng.normal(scale=1.5, size=254) for _ in range(3)]
    assert core.reference_taps(PAPER) == 1 and core.reference_taps(IMPROVED) == 3
    measured = core.calibrate(IMPROVED, taps)
    assert measured.sigma_n_px == pytest.approx(1.5, rel=0.1)
    np.testing.assert_allclose(measured.reference, np.mean(taps, axis=0))
    paper = core.calibrate(PAPER, taps[:1])
    assert paper.sigma_n_px is None and np.array_equal(paper.reference, taps[0])


def _energy_line(half_mm: float, free: float = 10.0, pressing: float = 110.0) -> list[float]:
    """Pin movements along a 21-tap line (−10…10 mm, outward) whose energy falls from pressing to free
    space through half way at ``half_mm``."""
    positions = np.linspace(-10, 10, 21)
    coverage = 1.0 / (1.0 + np.exp((positions - half_mm) / 1.5))
    return list(np.sqrt(free**2 + coverage * (pressing**2 - free**2)))


def test_a_line_added_at_a_step_is_labelled_by_its_energy_half_point_from_the_bootstrap_lines() -> None:
    boot = _view(_energy_line(0.6))
    started = core.start_energy(_state((0, 0)), boot)
    assert started.start_half_mm == pytest.approx(0.6, abs=0.01)
    line = _view(_energy_line(3.1), start_half_mm=started.start_half_mm, steps=7)
    assert core.line_edge(IMPROVED, line) == pytest.approx(2.5, abs=0.02)
    early = _view(_energy_line(3.1), start_half_mm=started.start_half_mm, steps=6)
    assert core.line_edge(IMPROVED, early) is None  # corner_start may still read the first steps
    with pytest.raises(ConfigError, match="from_step"):
        r.EnergyLabels(from_step=-1)
    assert core.line_edge(PAPER, line) is None  # the paper: the model's dissimilarity labels
    assert core.line_edge(IMPROVED, _view(_energy_line(3.1), steps=9)) is None  # no bootstrap half-point
    pressing_all = _view([110.0] * 21, start_half_mm=0.6, steps=9)  # never reaches free space: no crossing
    assert core.line_edge(IMPROVED, pressing_all) is None
    beyond = _view(_energy_line(9.5), start_half_mm=-1.0, steps=9)  # the edge would lie past the line's end
    assert core.line_edge(IMPROVED, beyond) is None
    assert "energy_labels" in [r["rule"] for r in IMPROVED.as_dict()["rules"]]


def _coverage_line(coverage: list[float], free: float = 10.0, pressing: float = 110.0) -> list[float]:
    """Pin movements of a line whose taps cover ``coverage`` of the way from free space to pressing."""
    return list(np.sqrt(free**2 + np.asarray(coverage) * (pressing**2 - free**2)))


def test_a_step_line_whose_energy_never_crosses_half_way_is_retaken_toward_the_edge_not_learnt() -> None:
    # inner quarter presses only 0.35 of the way, the outer end touches nothing: the contact gate lets it
    # through (it touches, and presses over 0.2), but the line lies outside the edge
    outside = _coverage_line([0.35] * 6 + list(np.linspace(0.3, 0.0, 7)) + [0.0] * 8)
    inside = _coverage_line([1.0] * 14 + [0.9, 0.7, 0.6, 0.5, 0.4, 0.2, 0.0])  # outer quarter 0.34 > 0.25
    started = {"start_half_mm": 0.6, "steps": 9, "lines_added": 1}
    for norms, end, way, side in ((outside, -10.0, -1.0, "outside"), (inside, 10.0, 1.0, "inside")):
        view = _view(norms, **started)
        assert core.line_contact(IMPROVED, view) is Contact.EDGE
        kept = core.judge_line(IMPROVED, view)
        assert isinstance(kept, KeepOut) and kept.edge_mm == end and kept.contact is Contact.UNKNOWN
        assert f"lies {side} the edge" in kept.reason
        outcome = LineOutcome(Frame(np.zeros(2), np.array([1.0, 0.0]), 0.0), kept.edge_mm, False,
                              kept.contact, 0.0, 10.0)
        retake = core.after_line(IMPROVED, outcome, 0, final=False)
        assert isinstance(retake, Retake) and retake.centre_mm == way * 10.0
        # still not crossing after the rule's two retakes: the model labels it, as the paper would
        assert isinstance(core.judge_line(IMPROVED, _view(norms, attempt=1, **started)), KeepOut)
        assert isinstance(core.judge_line(IMPROVED, _view(norms, attempt=2, **started)), LabelLine)
    assert isinstance(core.judge_line(IMPROVED, _view(_energy_line(3.1), **started)), LabelLine)  # crosses
    early = _view(outside, start_half_mm=0.6, steps=6, lines_added=1)  # corner_start may still read it
    assert isinstance(core.judge_line(IMPROVED, early), LabelLine)
    assert isinstance(core.judge_line(PAPER, _view(outside, PAPER, **started)), AddLine)
    off = Policy(IMPROVED.settings, tuple(dataclasses.replace(x, retakes=0) if isinstance(x, r.EnergyLabels)
                                          else x for x in IMPROVED.rules), IMPROVED.preset)
    assert isinstance(core.judge_line(off, _view(outside, off, **started)), LabelLine)
    with pytest.raises(ConfigError, match="retakes"):
        r.EnergyLabels(retakes=-1)


def test_a_bootstrap_line_is_never_kept_out_by_its_energy() -> None:
    outside = _coverage_line([0.35] * 6 + list(np.linspace(0.3, 0.0, 7)) + [0.0] * 8)
    view = core.line_view(_state((0, 0), start_half_mm=0.6, steps=9), IMPROVED, np.linspace(-10, 10, 21),
                          np.array([[n, 0.0] for n in outside]), phase=Phase.BOOTSTRAP_LINE)
    assert not isinstance(core.judge_line(IMPROVED, view), KeepOut)
