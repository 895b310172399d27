"""Planar work-frame poses ↔ the controller's poses.

The controller's work object *is* the work frame (set at connect with set work object) and its tool is
the TacTip's TCP (set with set tool), so a controller pose is the TCP in the work frame. In the TacTip
labs' convention the work frame's z axis points down into the object (work frame rotated 180° about x
and z of the base), so pressing is +z. The sensor stays upright: its orientation in the work frame is a
rotation θ about the tool z axis, quaternion (cos θ/2, 0, 0, sin θ/2).

Frames given as six numbers are (x, y, z mm, rx, ry, rz deg) with intrinsic x-y-z Euler angles
(R = Rx·Ry·Rz), cri's default axes ``'rxyz'``, so work frames and TCPs from TacTip lab configs carry over.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from edgetrace.services.arm.abb_protocol import CartesianPose
from edgetrace.shared.rig_messages import Pose

Quaternion = tuple[float, float, float, float]


def quaternion_from_euler_deg(rx: float, ry: float, rz: float) -> Quaternion:
    """Unit quaternion (w, x, y, z) of intrinsic x-y-z rotations in degrees (R = Rx·Ry·Rz), w ≥ 0."""
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)
    for angle, axis in ((rx, 0), (ry, 1), (rz, 2)):
        half = math.radians(angle) / 2.0
        v = [0.0, 0.0, 0.0]
        v[axis] = math.sin(half)
        q = _multiply(q, (math.cos(half), v[0], v[1], v[2]))
    return _canonical(q)


def _multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def frame_pose(frame: Sequence[float]) -> CartesianPose:
    """A six-number frame (x, y, z mm, rx, ry, rz deg) as a controller pose."""
    x, y, z, rx, ry, rz = frame
    return CartesianPose(x, y, z, *quaternion_from_euler_deg(rx, ry, rz))


def to_controller(pose: Pose, z_mm: float) -> CartesianPose:
    """The controller pose of the upright sensor at planar ``pose`` and work-frame height ``z_mm``."""
    half = pose.theta_rad / 2.0
    return CartesianPose(pose.x_mm, pose.y_mm, z_mm, *_canonical((math.cos(half), 0.0, 0.0, math.sin(half))))


def from_controller(cp: CartesianPose) -> tuple[Pose, float]:
    """(planar pose, z mm) of a controller pose; θ is the rotation about z, wrapped to (−π, π]."""
    qw, _qx, _qy, qz = _canonical((cp.qw, cp.qx, cp.qy, cp.qz))
    theta = wrap_angle(2.0 * math.atan2(qz, qw))
    return Pose(x_mm=cp.x, y_mm=cp.y, theta_rad=theta), cp.z


def tilt_deg(cp: CartesianPose) -> float:
    """How far the tool z axis is from the work frame's z axis, in degrees (0 for an upright sensor)."""
    _qw, qx, qy, _qz = _canonical((cp.qw, cp.qx, cp.qy, cp.qz))
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))


def rotation_deg(a: CartesianPose, b: CartesianPose) -> float:
    """The angle of the rotation from orientation ``a`` to ``b`` (what a MoveL turns through), degrees."""
    qa = _canonical((a.qw, a.qx, a.qy, a.qz))
    qb = _canonical((b.qw, b.qx, b.qy, b.qz))
    dot = abs(sum(x * y for x, y in zip(qa, qb, strict=True)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def distance_mm(a: CartesianPose, b: CartesianPose) -> float:
    return math.dist((a.x, a.y, a.z), (b.x, b.y, b.z))


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (−π, π]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _canonical(q: Sequence[float]) -> Quaternion:
    """Normalised, first non-zero component positive (q and −q are the same rotation)."""
    norm = math.sqrt(sum(v * v for v in q))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"quaternion must be finite and non-zero; got {tuple(q)}")
    lead = next((v for v in q if abs(v) > 1e-12 * norm), 1.0)
    sign = -1.0 if lead < 0 else 1.0
    w, x, y, z = (sign * v / norm for v in q)
    return (w, x, y, z)
