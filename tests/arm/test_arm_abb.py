"""The ABB backend against the fake controller: configuration at connect, moves, taps, refusals with
nothing sent, stop/clear, and recovery after the socket drops mid-tap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_arm import AbbArm
from edgetrace.services.arm.abb_protocol import CartesianPose, Command
from edgetrace.services.arm.errors import ConnectionLost, ControllerRefused
from edgetrace.shared.errors import SafetyError
from edgetrace.shared.rig_messages import Pose

from .conftest import fast_settings
from .fake_controller import FakeController


@pytest.fixture
def arm(fake, settings):
    with AbbArm(settings) as connected:
        yield connected


def zs(fake: FakeController) -> list[float]:
    return [round(m.fields[2], 3) for m in fake.moves]


def test_connect_sets_tool_work_object_and_a_fine_zone_then_reads_the_pose(fake, arm):
    assert fake.commands()[:5] == [Command.INFO, Command.SET_TOOL, Command.SET_WORK_OBJECT, Command.SET_ZONE,
                                   Command.GET_POSE]
    assert fake.state.tool.values() == pytest.approx((0, 0, 89.1, 1, 0, 0, 0))
    assert fake.state.work_object.values() == pytest.approx((400, 0, 300, 0, 0, 1, 0), abs=1e-6)
    assert fake.state.zone[0] == 1.0
    assert arm.known_pose() == Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)
    assert fake.moves == []


def test_move_goes_to_the_pose_at_the_approach_height(fake, arm):
    reached = arm.move(Pose(x_mm=-20.0, y_mm=10.0, theta_rad=0.5))
    assert (reached.x_mm, reached.y_mm) == pytest.approx((-20.0, 10.0), abs=1e-4)
    assert reached.theta_rad == pytest.approx(0.5, abs=1e-6)
    assert zs(fake) == [0.0]
    assert arm.pose() == reached


def test_a_tap_travels_presses_the_depth_and_comes_back(fake, arm):
    seen: list[tuple[Pose, list[float]]] = []
    reached = arm.tap(Pose(x_mm=-5.0, y_mm=3.0, theta_rad=-0.2),
                      on_press=lambda above: seen.append((above, zs(fake))) or 1).pose
    assert zs(fake) == [0.0, 5.0, 0.0]
    assert np.array([m.fields[:2] for m in fake.moves]) == pytest.approx(np.array([(-5.0, 3.0)] * 3))
    above, moves_before_press = seen[0]
    assert moves_before_press == [0.0] and above.x_mm == pytest.approx(-5.0)
    assert reached.theta_rad == pytest.approx(-0.2, abs=1e-6)
    assert fake.state.speed[0] == 1000.0  # the press ran at the tap speed


def test_a_tap_of_a_given_depth(fake, arm):
    arm.tap(Pose(x_mm=0.0, y_mm=0.0), depth_mm=2.5)
    assert zs(fake) == [0.0, 2.5, 0.0]


@pytest.mark.parametrize(("pose", "depth", "limit"), [
    (Pose(x_mm=55.0, y_mm=0.0), None, "x_max_mm"),
    (Pose(x_mm=-151.0, y_mm=0.0), None, "x_min_mm"),
    (Pose(x_mm=0.0, y_mm=120.0), None, "y_max_mm"),
    (Pose(x_mm=0.0, y_mm=0.0), 9.0, "z_floor_mm"),
    (Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(100)), None, "max_rotation_deg"),
])
def test_unsafe_taps_and_moves_are_refused_with_nothing_sent(fake, arm, pose, depth, limit):
    before = len(fake.received)
    with pytest.raises(SafetyError, match=limit):
        arm.tap(pose, depth)
    if depth is None:
        with pytest.raises(SafetyError, match=limit):
            arm.move(pose)
    assert fake.moves == [] and len(fake.received) == before


def test_rotations_add_up_only_one_limit_at_a_time(fake, arm):
    arm.move(Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(80)))
    arm.move(Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(160)))
    with pytest.raises(SafetyError, match="max_rotation_deg"):
        arm.move(Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(10)))
    assert len(fake.moves) == 2


def test_stop_refuses_motion_until_clear(fake, arm):
    arm.stop("operator")
    with pytest.raises(SafetyError, match="a stop is in force"):
        arm.move(Pose(x_mm=1.0, y_mm=0.0))
    with pytest.raises(SafetyError, match="a stop is in force"):
        arm.tap(Pose(x_mm=1.0, y_mm=0.0))
    assert fake.moves == []
    assert arm.pose() == Pose(x_mm=0.0, y_mm=0.0)  # reading is still allowed
    arm.clear()
    arm.move(Pose(x_mm=1.0, y_mm=0.0))
    assert len(fake.moves) == 1


def test_a_stop_before_the_press_cancels_the_press(fake, arm):
    with pytest.raises(SafetyError, match="a stop is in force"):
        arm.tap(Pose(x_mm=-3.0, y_mm=0.0), on_press=lambda _above: arm.stop("edge lost") or 1)
    assert zs(fake) == [0.0]


def test_a_press_under_way_when_stop_arrives_still_retracts():
    arms: list[AbbArm] = []

    class StopOnPress(FakeController):
        def _perform(self, client, command, fields):
            if command is Command.MOVE_LINEAR and fields[2] > 0:
                arms[0].stop("during the press")
            return super()._perform(client, command, fields)

    with StopOnPress() as stopper, AbbArm(fast_settings(stopper.port)) as stopping:
        arms.append(stopping)
        stopping.tap(Pose(x_mm=0.0, y_mm=5.0))
        assert zs(stopper) == [0.0, 5.0, 0.0]
        assert stopping.stopped
        with pytest.raises(SafetyError, match="stop"):
            stopping.move(Pose(x_mm=0.0, y_mm=0.0))
        assert len(stopper.moves) == 3


def test_socket_dropped_mid_tap_fails_clearly_then_the_arm_recovers(fake, arm):
    arm.tap(Pose(x_mm=-10.0, y_mm=0.0))
    connections = fake.connections
    fake.drop_during_move(2)  # the press of the next tap
    with pytest.raises(ConnectionLost) as info:
        arm.tap(Pose(x_mm=-12.0, y_mm=1.0))
    text = str(info.value)
    assert "the tap press leg of the tap failed" in text
    assert "reconnected and read the pose at x=-12.00, y=1.00, z=5.00 mm" in text
    assert "nothing was resent" in text
    assert fake.connections == connections + 1
    after_drop = fake.received[[r.connection for r in fake.received].index(fake.connections):]
    assert [r.command for r in after_drop[:5]] == [Command.INFO, Command.SET_TOOL, Command.SET_WORK_OBJECT,
                                                   Command.SET_ZONE, Command.GET_POSE]
    assert zs(fake) == [0.0, 5.0, 0.0, 0.0, 5.0]  # the press was not resent

    # the fault latched: the next tap is refused with nothing sent, until clear
    sent = len(fake.received)
    with pytest.raises(SafetyError, match=r"a hardware error is latched \(tap: the tap press leg") as refused:
        arm.tap(Pose(x_mm=-14.0, y_mm=1.0))
    assert refused.value.field == "fault" and "send arm/clear" in str(refused.value)
    assert arm.stopped and "lost the connection" in arm.fault
    assert len(fake.received) == sent
    arm.clear()
    assert not arm.stopped and arm.fault == ""
    arm.tap(Pose(x_mm=-14.0, y_mm=1.0))
    # the next tap starts by lifting the sensor straight out of the object, then travels
    new = fake.moves[5:]
    assert np.array([m.fields[:3] for m in new[:2]]) == pytest.approx(np.array([(-12, 1, 0), (-14, 1, 0)]))
    assert zs(fake)[5:] == [0.0, 0.0, 5.0, 0.0]


def test_a_controller_that_goes_away_is_reached_again_on_the_next_request(settings):
    with FakeController() as first, AbbArm(fast_settings(first.port)) as arm:
        first.drop_during_move(1)
        with pytest.raises(ConnectionLost):
            arm.move(Pose(x_mm=-1.0, y_mm=0.0))
        with pytest.raises(SafetyError, match="hardware error is latched"):
            arm.move(Pose(x_mm=-2.0, y_mm=0.0))
        arm.clear()
        assert arm.move(Pose(x_mm=-2.0, y_mm=0.0)).x_mm == pytest.approx(-2.0)


def test_a_parked_arm_outside_the_box_is_not_moved():
    with FakeController(pose=CartesianPose(120.0, 0.0, 0.0)) as fake, AbbArm(fast_settings(fake.port)) as arm:
        with pytest.raises(SafetyError, match="current pose x = 120 mm is outside the workspace box"):
            arm.move(Pose(x_mm=0.0, y_mm=0.0))
        assert fake.moves == []


def test_frames_given_in_the_settings_reach_the_controller():
    with FakeController() as fake, AbbArm(fast_settings(fake.port, tcp=(1.0, 2.0, 100.0, 0.0, 0.0, 90.0))):
        expected = frames.frame_pose((1.0, 2.0, 100.0, 0.0, 0.0, 90.0))
        assert fake.state.tool.values() == pytest.approx(expected.values(), abs=1e-6)


def test_a_move_the_controller_refuses_keeps_the_connection_and_rereads_the_pose():
    with FakeController(reach_mm=60.0) as fake, AbbArm(fast_settings(fake.port)) as arm:
        with pytest.raises(ControllerRefused) as info:
            arm.move(Pose(x_mm=-100.0, y_mm=0.0))  # inside the box, beyond this fake's reach
        assert "the travel leg of the move failed" in str(info.value)
        assert "read the pose at x=0.00, y=0.00, z=0.00 mm; nothing was resent" in str(info.value)
        assert fake.connections == 1 and len(fake.moves) == 1
        assert arm.stopped and "the travel leg of the move failed" in arm.fault  # a refused leg latches too
        with pytest.raises(SafetyError, match="hardware error is latched"):
            arm.move(Pose(x_mm=-40.0, y_mm=0.0))
        assert len(fake.moves) == 1
        arm.clear()
        assert arm.move(Pose(x_mm=-40.0, y_mm=0.0)).x_mm == pytest.approx(-40.0)
