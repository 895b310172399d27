"""The simulated backend keeps the bridge's rotation rules and latches its failures: the per-move and
cumulative limits (θ unwrapped), unwind in legs, and a simulator error holding every motion until clear."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from edgetrace.shared.errors import HardwareError, SafetyError
from edgetrace.shared.messages import Message
from edgetrace.shared.rig_messages import Pose
from edgetrace.sim.rig import SimRig, SimSettings
from edgetrace.sim.sim_arm import SimArm

SMALL = SimSettings(width=128, height=128, frames_per_tap=5, noise_scale=0.0)


@pytest.fixture
def published() -> list[Message]:
    return []


@pytest.fixture
def arm(published) -> Iterator[SimArm]:
    simulated = SimArm(SimRig(None, settings=SMALL), published.append)
    try:
        yield simulated
    finally:
        simulated.disconnect()


def at(theta_deg: float, x: float = 5.0) -> Pose:
    return Pose(x_mm=x, y_mm=0.0, theta_rad=math.radians(theta_deg))


def test_taps_in_45_degree_steps_are_refused_past_270_and_publish_nothing(arm, published):
    for k in range(7):
        assert math.degrees(arm.tap(at(45.0 * k)).pose.theta_rad) == pytest.approx(45.0 * k)
    frames = len(published)
    with pytest.raises(SafetyError, match=r"θ = 315\.0° is beyond the cumulative rotation limit ±270°") \
            as info:
        arm.tap(at(315.0), on_press=lambda _pose: pytest.fail("a refused tap must not start"))
    assert info.value.field == "pose.theta_rad" and len(published) == frames
    with pytest.raises(SafetyError, match="more than max_rotation_deg = 90"):
        arm.move(at(170.0))


def test_unwind_turns_back_a_whole_turn_and_the_trace_goes_on(arm):
    for theta in (80.0, 160.0, 240.0, 250.0):
        arm.move(at(theta))
    with pytest.raises(SafetyError, match=r"then aim at -80\.0°"):
        arm.tap(at(280.0))
    moves: list[float] = []
    real_move = arm.rig.move

    def spy(pose: Pose) -> Pose:
        moves.append(math.degrees(pose.theta_rad))
        return real_move(pose)

    arm.rig.move = spy  # type: ignore[method-assign]
    unwound = arm.unwind(-1)
    assert math.degrees(unwound.theta_rad) == pytest.approx(-110.0)
    assert moves == pytest.approx([250.0 - 72.0 * (i + 1) for i in range(5)])  # five legs of 72°
    assert (unwound.x_mm, unwound.y_mm) == pytest.approx((5.0, 0.0))
    assert math.degrees(arm.tap(at(-80.0)).pose.theta_rad) == pytest.approx(-80.0)


def test_an_unwind_past_the_limit_is_refused_without_moving(arm):
    arm.move(at(30.0))
    with pytest.raises(SafetyError, match=r"θ = -330\.0° is beyond"):
        arm.unwind(-1)
    assert math.degrees(arm.pose().theta_rad) == pytest.approx(30.0)


def test_a_simulator_failure_latches_until_clear(arm, published):
    def broken(*_args: object) -> None:
        raise RuntimeError("physics server went away")

    real_tap, arm.rig.tap = arm.rig.tap, broken  # type: ignore[method-assign]
    with pytest.raises(HardwareError, match="sim tap 7 failed: RuntimeError: physics server went away"):
        arm.tap(at(0.0), on_press=lambda _pose: 7)
    arm.rig.tap = real_tap  # type: ignore[method-assign]
    assert arm.stopped and "physics server went away" in arm.fault
    for motion in (lambda: arm.tap(at(0.0)), lambda: arm.move(at(0.0)), lambda: arm.unwind(1)):
        with pytest.raises(SafetyError, match="a hardware error is latched") as info:
            motion()
        assert info.value.field == "fault"
    assert published == []
    arm.clear()
    assert arm.tap(at(0.0)).frames == 5


def test_a_new_stimulus_starts_the_turn_count_from_its_own_pose(arm):
    for theta in (80.0, 160.0, 240.0):
        arm.move(at(theta))
    arm.replace(SimRig(None, settings=SMALL))
    arm.move(at(80.0))  # from 0 again
    with pytest.raises(SafetyError, match="more than max_rotation_deg"):
        arm.move(at(240.0))


def test_the_sim_limits_are_checked():
    with SimRig(None, settings=SMALL) as rig, \
            pytest.raises(ValueError, match="max_total_rotation_deg must be at least 180"):
        SimArm(rig, lambda _m: None, max_total_rotation_deg=90.0)
