"""Planar work-frame poses ↔ controller poses, and the Euler convention of the frames settings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_protocol import CartesianPose
from edgetrace.shared.rig_messages import Pose


@pytest.mark.parametrize("angles", [(180, 0, 180), (0, 0, 0), (30, -20, 75), (-90, 45, 10), (170, 80, -120)])
def test_euler_frames_are_intrinsic_xyz_as_cri_rxyz(angles):
    w, x, y, z = frames.quaternion_from_euler_deg(*angles)
    expected = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()  # uppercase: intrinsic
    assert Rotation.from_quat([x, y, z, w]).as_matrix() == pytest.approx(expected, abs=1e-12)
    assert next(v for v in (w, x, y, z) if abs(v) > 1e-9) > 0  # one sign of q and −q, always the same


def test_the_labs_work_frame_points_z_down():
    wf = frames.frame_pose((400, 0, 300, 180, 0, 180))
    assert (wf.x, wf.y, wf.z) == (400, 0, 300)
    assert (wf.qw, wf.qx, wf.qy, wf.qz) == pytest.approx((0.0, 0.0, 1.0, 0.0), abs=1e-12)
    z_axis = Rotation.from_quat([wf.qx, wf.qy, wf.qz, wf.qw]).apply([0, 0, 1])
    assert z_axis == pytest.approx([0, 0, -1], abs=1e-12)


@pytest.mark.parametrize("theta", [0.0, 0.3, -1.2, math.pi / 2, 3.1, -3.1, math.pi])
def test_planar_pose_round_trips_through_the_controller_pose(theta):
    cp = frames.to_controller(Pose(x_mm=-12.0, y_mm=7.5, theta_rad=theta), 4.0)
    assert cp.z == 4.0 and cp.qx == 0.0 and cp.qy == 0.0
    pose, z = frames.from_controller(cp)
    assert (pose.x_mm, pose.y_mm, z) == (-12.0, 7.5, 4.0)
    assert math.isclose(math.cos(pose.theta_rad - theta), 1.0, abs_tol=1e-12)
    assert -math.pi < pose.theta_rad <= math.pi
    assert frames.tilt_deg(cp) == pytest.approx(0.0, abs=1e-9)


def test_theta_is_a_rotation_about_the_tool_z_axis():
    cp = frames.to_controller(Pose(x_mm=0, y_mm=0, theta_rad=math.pi / 2), 0.0)
    x_axis = Rotation.from_quat([cp.qx, cp.qy, cp.qz, cp.qw]).apply([1, 0, 0])
    assert x_axis == pytest.approx([0, 1, 0], abs=1e-12)


def test_a_negated_quaternion_reads_as_the_same_pose():
    cp = frames.to_controller(Pose(x_mm=1, y_mm=2, theta_rad=2.0), 0.0)
    flipped = CartesianPose(cp.x, cp.y, cp.z, -cp.qw, -cp.qx, -cp.qy, -cp.qz)
    assert frames.from_controller(flipped)[0].theta_rad == pytest.approx(2.0)


def test_rotation_between_orientations_is_the_shortest_turn():
    a = frames.to_controller(Pose(x_mm=0, y_mm=0, theta_rad=math.radians(170)), 0.0)
    b = frames.to_controller(Pose(x_mm=0, y_mm=0, theta_rad=math.radians(-170)), 0.0)
    assert frames.rotation_deg(a, b) == pytest.approx(20.0)


def test_tilt_measures_how_far_the_tool_leans():
    w, x, y, z = frames.quaternion_from_euler_deg(5.0, 0.0, 40.0)
    assert frames.tilt_deg(CartesianPose(0, 0, 0, w, x, y, z)) == pytest.approx(5.0)


def test_wrap_angle():
    assert frames.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert frames.wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert np.isclose(frames.wrap_angle(7.0), 7.0 - 2 * math.pi)
