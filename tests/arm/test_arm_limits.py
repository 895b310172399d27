"""The limits both backends share: one tap-depth range, the rotation per move and in total (θ unwrapped),
and the legs of an unwind."""

from __future__ import annotations

import math
import re

import msgspec
import pytest

from edgetrace.shared.errors import MessageError, SafetyError
from edgetrace.shared.limits import (
    TAP_DEPTH_MM,
    check_rotation,
    check_tap_depth,
    check_total_rotation_limit,
    is_tap_depth,
    turns_to_unwind,
    unwind_angles,
)
from edgetrace.shared.messages import decode, encode
from edgetrace.shared.rig_messages import LeaseRequest, TapRequest, UnwindRequest

LIMITS = {"max_rotation_deg": 90.0, "max_total_rotation_deg": 270.0}


def test_one_tap_depth_range_open_below_closed_above():
    assert TAP_DEPTH_MM == (0.0, 10.0)
    assert [is_tap_depth(d) for d in (0.0, 1e-9, 10.0, 10.0001, math.nan, math.inf)] == [
        False, True, True, False, False, False]
    assert check_tap_depth(4.0) == 4.0
    with pytest.raises(ValueError, match=r"tap_depth_mm must be in \(0, 10\] mm; got 0.0"):
        check_tap_depth(0.0, "tap_depth_mm")
    with pytest.raises(SafetyError, match="depth must be in"):
        check_tap_depth(11.0, "depth", SafetyError)


def test_a_tap_request_with_a_bad_depth_names_the_field():
    bad = msgspec.msgpack.encode({"pose": {"x_mm": 0.0, "y_mm": 0.0}, "depth_mm": 12.0})
    with pytest.raises(MessageError, match=r"depth_mm must be in \(0, 10\]") as info:
        decode(bad, TapRequest)
    assert info.value.field == "depth_mm"


@pytest.mark.parametrize(("current", "target", "says"), [
    (0.0, 95.0, "turns the sensor by 95.0°, more than max_rotation_deg = 90"),
    (200.0, 280.0, "θ = 280.0° is beyond the cumulative rotation limit ±270°"),
    (-200.0, -271.0, "θ = -271.0° is beyond"),
    (170.0, -170.0, "turns the sensor by 340.0°"),  # the same orientation as 190°, but a different turn
])
def test_rotation_refusals_say_which_limit(current, target, says):
    with pytest.raises(SafetyError, match=re.escape(says)) as info:
        check_rotation(math.radians(current), math.radians(target), **LIMITS)
    assert info.value.field == "pose.theta_rad"


def test_a_refusal_beyond_the_total_says_how_to_unwind():
    with pytest.raises(SafetyError, match=r"unwind first \(arm/unwind with turns=-1\), then aim at -80\.0°"):
        check_rotation(math.radians(250.0), math.radians(280.0), **LIMITS)
    check_rotation(math.radians(250.0 - 360.0), math.radians(280.0 - 360.0), **LIMITS)
    check_rotation(math.radians(180.0), math.radians(270.0), **LIMITS)  # the edges are allowed


@pytest.mark.parametrize(("turns", "max_deg", "legs"), [(-1, 90.0, 5), (1, 90.0, 5), (2, 45.0, 17),
                                                        (-1, 180.0, 3), (1, 120.0, 4)])
def test_unwind_legs_are_equal_and_strictly_within_the_per_move_limit(turns, max_deg, legs):
    start = 4.5
    angles = unwind_angles(start, turns, max_deg)
    assert len(angles) == legs and angles[-1] == start + 2 * math.pi * turns
    steps = [b - a for a, b in zip([start, *angles[:-1]], angles, strict=True)]
    assert all(math.degrees(abs(s)) < min(max_deg, 180.0) for s in steps)
    assert all(math.copysign(1, s) == math.copysign(1, turns) for s in steps)
    assert max(steps) - min(steps) < 1e-9


@pytest.mark.parametrize("turns", [0, 5, -5, True, 1.5])
def test_unwind_turns_are_bounded_whole_turns(turns):
    with pytest.raises(ValueError, match="turns must be a non-zero integer in"):
        unwind_angles(0.0, turns, 90.0)
    with pytest.raises(MessageError) as info:
        decode(msgspec.msgpack.encode({"turns": turns, "lease_id": "abc"}), UnwindRequest)
    assert info.value.field == "turns"
    assert decode(encode(UnwindRequest(turns=-1)), UnwindRequest).turns == -1


@pytest.mark.parametrize(("per_move", "total", "says"), [
    (90.0, 269.0, r"max_total_rotation_deg must be at least 180 \+ max_rotation_deg \(270"),
    (200.0, 270.0, "max_rotation_deg must be at most 180"),
    (0.0, 270.0, "max_rotation_deg must be positive"),
    (90.0, math.nan, "max_total_rotation_deg must be positive"),
])
def test_bad_rotation_limits_are_refused(per_move, total, says):
    with pytest.raises(ValueError, match=says):
        check_total_rotation_limit(per_move, total)


@pytest.mark.parametrize(("holder", "alive_key", "field"), [
    ("", "edgetrace/@v1/@alive/sim/run/host-1", "holder"),
    ("run\n", "edgetrace/@v1/@alive/sim/run/host-1", "holder"),
    ("run", "edgetrace/@v1/@alive/**", "alive_key"),
    ("run", "edgetrace/@v1/@alive/run/host-1", "alive_key"),
    ("run", "edgetrace/@v1/@alive/-/run/host-1", "alive_key"),
    ("run", "edgetrace/@v1/rig/sim/arm/tap", "alive_key"),
])
def test_a_lease_request_checks_its_holder_and_token_key(holder, alive_key, field):
    with pytest.raises(ValueError, match=f"{field} must be"):
        LeaseRequest(holder=holder, alive_key=alive_key)


@pytest.mark.parametrize(("target_deg", "turns"), [(0.0, 0), (180.0, 0), (-180.0, 0), (180.5, -1),
                                                   (270.0, -1), (-200.0, 1), (545.0, -2)])
def test_turns_to_unwind_bring_the_target_within_half_a_turn(target_deg, turns):
    assert turns_to_unwind(math.radians(target_deg)) == turns
    assert abs(target_deg + 360.0 * turns) <= 180.0


@pytest.mark.parametrize("current_deg", [91.0, 135.0, 180.0, 269.0])
def test_unwinding_before_a_move_past_half_a_turn_always_fits_the_limits(current_deg):
    """The policy's rule: before a move to θ beyond ±180°, unwind; from any θ a move could come from."""
    target = math.radians(current_deg + 89.0)
    turns = turns_to_unwind(target)
    if turns:
        current = math.radians(current_deg)
        check_rotation(current, current + 2 * math.pi * turns, max_rotation_deg=math.inf,
                       max_total_rotation_deg=270.0)
        check_rotation(current + 2 * math.pi * turns, target + 2 * math.pi * turns, **LIMITS)
