"""The ABB backend's cumulative rotation limit and unwind against the fake controller: θ tracked unwrapped,
refusals beyond ±270° with nothing sent, and an unwind that lifts, turns back in legs within the per-move
limit and comes down, after which the trace goes on a turn lower."""

from __future__ import annotations

import itertools
import math

import pytest

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_arm import AbbArm
from edgetrace.services.arm.abb_protocol import CartesianPose, Command
from edgetrace.services.arm.errors import ConnectionLost
from edgetrace.shared.errors import SafetyError
from edgetrace.shared.rig_messages import Pose

from .conftest import fast_settings
from .fake_controller import FakeController


@pytest.fixture
def arm(fake, settings):
    with AbbArm(settings) as connected:
        yield connected


def at(theta_deg: float, x: float = -5.0) -> Pose:
    return Pose(x_mm=x, y_mm=0.0, theta_rad=math.radians(theta_deg))


def sent(fake: FakeController) -> list[CartesianPose]:
    return [CartesianPose(*m.fields) for m in fake.moves]


def turn_to(arm: AbbArm, theta_deg: float) -> None:
    """Move to ``theta_deg`` from 0 in steps within the per-move limit."""
    steps = math.ceil(abs(theta_deg) / 80.0)
    for i in range(1, steps + 1):
        arm.move(at(theta_deg * i / steps))


def test_ten_taps_in_45_degree_steps_are_refused_past_270_with_nothing_sent(fake, arm):
    for k in range(7):  # 0° … 270°
        reached = arm.tap(at(45.0 * k))
        assert math.degrees(reached.pose.theta_rad) == pytest.approx(45.0 * k, abs=1e-3)  # unwrapped
    before = len(fake.received)
    with pytest.raises(SafetyError, match=r"θ = 315\.0° is beyond the cumulative rotation limit ±270°") \
            as info:
        arm.tap(at(315.0))
    assert info.value.field == "pose.theta_rad" and "arm/unwind with turns=-1" in info.value.message
    assert len(fake.received) == before and len(fake.moves) == 21
    with pytest.raises(SafetyError, match="cumulative rotation limit"):
        arm.move(at(315.0))
    assert len(fake.received) == before


def test_unwind_lifts_turns_back_in_legs_and_comes_down_then_the_next_tap_goes_on(fake, arm):
    turn_to(arm, 250.0)
    assert math.degrees(arm.pose().theta_rad) == pytest.approx(250.0, abs=1e-3)  # not the -110° it reads
    with pytest.raises(SafetyError, match=r"then aim at -80\.0°"):
        arm.tap(at(280.0))
    first = len(fake.moves)

    unwound = arm.unwind(-1)

    assert math.degrees(unwound.theta_rad) == pytest.approx(250.0 - 360.0, abs=1e-3)
    assert (unwound.x_mm, unwound.y_mm) == pytest.approx((-5.0, 0.0), abs=1e-4)
    legs = sent(fake)[first - 1:]  # from the pose before the unwind
    assert [round(p.z, 3) for p in legs] == [0.0, -10.0] + [-10.0] * 5 + [0.0]  # lift, 5 turns, down
    assert all((p.x, p.y) == pytest.approx((-5.0, 0.0), abs=1e-6) for p in legs)
    turns = [frames.rotation_deg(a, b) for a, b in itertools.pairwise(legs[1:-1])]
    assert turns == pytest.approx([72.0] * 5, abs=1e-3)  # float32 on the wire
    assert frames.rotation_deg(legs[0], legs[1]) == pytest.approx(0.0, abs=1e-3)  # lift first, then turn

    arm.tap(at(280.0 - 360.0))  # θ − 2π: accepted
    assert math.degrees(arm.pose().theta_rad) == pytest.approx(-80.0, abs=1e-3)
    assert [round(p.z, 3) for p in sent(fake)[-3:]] == [0.0, 5.0, 0.0]


def test_an_unwind_that_would_pass_the_limit_is_refused_with_nothing_sent(fake, arm):
    turn_to(arm, 30.0)
    before = len(fake.received)
    with pytest.raises(SafetyError, match=r"θ = -330\.0° is beyond the cumulative rotation limit"):
        arm.unwind(-1)
    with pytest.raises(SafetyError, match=r"θ = 390\.0° is beyond"):
        arm.unwind(1)
    assert len(fake.received) == before


def test_an_unwind_out_of_a_press_lifts_out_of_the_object_first(fake, arm):
    turn_to(arm, 160.0)
    fake.drop_during_move(2)  # the press of the next tap: the sensor is left in the object
    with pytest.raises(ConnectionLost, match="tap press leg"):
        arm.tap(at(200.0))
    with pytest.raises(SafetyError, match="hardware error is latched"):
        arm.unwind(-1)
    arm.clear()
    first = len(fake.moves)
    arm.unwind(-1)
    assert [round(p.z, 3) for p in sent(fake)[first - 1:first + 1]] == [5.0, -10.0]  # straight out first
    assert math.degrees(arm.pose().theta_rad) == pytest.approx(-160.0, abs=1e-3)


def test_a_stop_during_an_unwind_holds_the_remaining_legs():
    arms: list[AbbArm] = []
    turn_legs: list[int] = []

    class StopOnSecondTurn(FakeController):
        def _perform(self, client, command, fields):
            if command is Command.MOVE_LINEAR and round(fields[2], 3) == -10.0:
                turn_legs.append(1)
                if len(turn_legs) == 3:  # the lift, then two turns
                    arms[0].stop("operator")
            return super()._perform(client, command, fields)

    with StopOnSecondTurn() as fake, AbbArm(fast_settings(fake.port)) as arm:
        arms.append(arm)
        turn_to(arm, 200.0)
        with pytest.raises(SafetyError, match=r"a stop is in force \(operator\)"):
            arm.unwind(-1)
        assert len(turn_legs) == 3 and arm.stopped and arm.fault == ""
        # the pose read says where the sensor stopped: two legs of 72° back, unwrapped
        assert math.degrees(arm.pose().theta_rad) == pytest.approx(200.0 - 144.0, abs=1e-3)


def test_theta_stays_unwrapped_across_a_reconnect(fake, arm):
    turn_to(arm, 240.0)
    arm.disconnect()
    arm.connect()
    assert math.degrees(arm.pose().theta_rad) == pytest.approx(240.0, abs=1e-3)
    with pytest.raises(SafetyError, match=r"θ = 300\.0° is beyond"):
        arm.move(at(300.0))


def test_the_cumulative_limit_and_unwind_height_are_settings():
    with FakeController() as fake, AbbArm(fast_settings(fake.port, max_total_rotation_deg=300.0,
                                                         unwind_lift_mm=20.0)) as arm:
        turn_to(arm, 290.0)
        with pytest.raises(SafetyError, match="±300°"):
            arm.move(at(301.0))
        arm.unwind(-1)
        assert min(round(p.z, 3) for p in sent(fake)) == -20.0
