"""The safety envelope and the settings: every limit refuses with an error that names it."""

from __future__ import annotations

import math

import pytest

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_protocol import CartesianPose
from edgetrace.services.arm.safety import Limits
from edgetrace.services.arm.settings import ArmSettings
from edgetrace.shared.arm import StopLatch
from edgetrace.shared.errors import ConfigError, SafetyError
from edgetrace.shared.rig_messages import Pose

LIMITS = Limits()
HOME = frames.to_controller(Pose(x_mm=0, y_mm=0, theta_rad=0), 0.0)


def at(x: float, y: float, z: float = 0.0, theta_deg: float = 0.0) -> CartesianPose:
    return frames.to_controller(Pose(x_mm=x, y_mm=y, theta_rad=math.radians(theta_deg)), z)


def test_the_defaults_are_the_labs_box():
    assert (LIMITS.x_min_mm, LIMITS.x_max_mm, LIMITS.y_min_mm, LIMITS.y_max_mm) == (-150, 50, -100, 100)
    assert (LIMITS.max_rotation_deg, LIMITS.max_total_rotation_deg) == (90, 270)


@pytest.mark.parametrize(("target", "limit", "field"), [
    (at(50.1, 0), "x_max_mm = 50", "pose.x_mm"),
    (at(-150.5, 0), "x_min_mm = -150", "pose.x_mm"),
    (at(0, 100.01), "y_max_mm = 100", "pose.y_mm"),
    (at(0, -101), "y_min_mm = -100", "pose.y_mm"),
    (at(0, 0, 8.5), "z_floor_mm = 8", "depth_mm"),
    (at(0, 0, -51), "z_min_mm = -50", "pose.z_mm"),
    (at(0, 0, 0, 91), "max_rotation_deg = 90", "pose.theta_rad"),
])
def test_each_limit_refuses_and_says_which(target, limit, field):
    with pytest.raises(SafetyError, match=limit) as info:
        LIMITS.check_move(HOME, target)
    assert info.value.field == field and info.value.code == "unsafe"


def test_the_edges_of_the_box_are_allowed():
    for target in (at(50, 100), at(-150, -100), at(0, 0, 8), at(0, 0, 0, 90), at(0, 0, 0, -90)):
        LIMITS.check_move(HOME, target)


def test_rotation_is_measured_from_the_current_orientation():
    LIMITS.check_move(at(0, 0, 0, 80), at(0, 0, 0, 160))
    with pytest.raises(SafetyError, match=r"turns the sensor by 100\.0°"):
        LIMITS.check_move(at(0, 0, 0, -50), at(0, 0, 0, 50))


def test_a_current_pose_outside_the_box_refuses_motion():
    with pytest.raises(SafetyError, match="current pose x = 70 mm is outside the workspace box"):
        LIMITS.check_move(at(70, 0), HOME)


def test_a_tilted_sensor_refuses_motion():
    w, x, y, z = frames.quaternion_from_euler_deg(10.0, 0.0, 0.0)
    with pytest.raises(SafetyError, match=r"tilts the sensor by 10\.0°"):
        LIMITS.check_move(HOME, CartesianPose(0, 0, 0, w, x, y, z))


@pytest.mark.parametrize("bad", [math.nan, math.inf, "3", None])
def test_non_finite_or_non_numeric_positions_are_refused(bad):
    with pytest.raises(SafetyError, match="must be a finite number"):
        LIMITS.check_position(0.0, bad, 0.0)


def test_speed_limits():
    LIMITS.check_speed(50.0, 90.0)
    with pytest.raises(SafetyError, match="max_linear_speed_mm_s"):
        LIMITS.check_speed(50.5, 10.0)
    with pytest.raises(SafetyError, match="max_angular_speed_deg_s"):
        LIMITS.check_speed(10.0, 0.0)


def test_stop_latch_holds_until_cleared():
    latch = StopLatch()
    latch.check()
    latch.stop("operator")
    with pytest.raises(SafetyError, match=r"stop is in force \(operator\); send arm/clear") as info:
        latch.check()
    assert info.value.field == "stopped" and info.value.code == "unsafe"
    latch.clear()
    latch.check()


def test_settings_default_to_loopback_and_the_labs_rig():
    s = ArmSettings.from_env({})
    assert (s.host, s.port) == ("127.0.0.1", 5000)
    assert s.tcp == (0.0, 0.0, 89.1, 0.0, 0.0, 0.0) and s.work_frame == (400.0, 0.0, 300.0, 180.0, 0.0, 180.0)
    assert s.tap_depth_mm == 5.0 and s.limits == Limits()


def test_settings_read_the_environment():
    s = ArmSettings.from_env({"EDGETRACE_ARM_HOST": "192.168.125.1", "EDGETRACE_ARM_TCP": "0,0,100,0,0,0",
                              "EDGETRACE_ARM_TAP_DEPTH_MM": "4", "EDGETRACE_ARM_X_MAX_MM": "60"})
    assert s.host == "192.168.125.1" and s.tcp[2] == 100.0
    assert s.tap_depth_mm == 4.0 and s.limits.x_max_mm == 60


@pytest.mark.parametrize(("env", "message"), [
    ({"EDGETRACE_ARM_PORT": "five"}, "EDGETRACE_ARM_PORT must be a int"),
    ({"EDGETRACE_ARM_PORT": "70000"}, "EDGETRACE_ARM_PORT must be in 1..65535"),
    ({"EDGETRACE_ARM_TCP": "0,0,89"}, "EDGETRACE_ARM_TCP must be six finite numbers"),
    ({"EDGETRACE_ARM_MOVE_SPEED_MM_S": "80"}, "EDGETRACE_ARM_MOVE_SPEED_MM_S must be in"),
    ({"EDGETRACE_ARM_TAP_DEPTH_MM": "9"}, "APPROACH_Z_MM \\+ TAP_DEPTH_MM must stay within"),
    ({"EDGETRACE_ARM_X_MIN_MM": "60"}, "x_min_mm must be below x_max_mm"),
    ({"EDGETRACE_ARM_MAX_TOTAL_ROTATION_DEG": "200"},
     r"max_total_rotation_deg must be at least 180 \+ max_rotation_deg \(270"),
    ({"EDGETRACE_ARM_UNWIND_LIFT_MM": "60"}, "APPROACH_Z_MM - UNWIND_LIFT_MM must not rise above z_min_mm"),
    ({"EDGETRACE_ARM_TAP_DEPTH_MM": "11"}, r"EDGETRACE_ARM_TAP_DEPTH_MM must be in \(0, 10\] mm"),
])
def test_bad_settings_name_the_variable(env, message):
    with pytest.raises(ConfigError, match=message):
        ArmSettings.from_env(env)
