"""Plane geometry of the policy: directions, the bootstrap gradient, exploration extrapolation, lines of
taps, the stop test, and distances to an outline. Points are (x, y) in mm in the work frame."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Vec = np.ndarray


def unit(v: Sequence[float] | Vec) -> Vec:
    """``v`` scaled to length 1; a (near) zero vector is an error, not a silent NaN."""
    arr = np.asarray(v, dtype=float)
    norm = float(np.hypot(arr[0], arr[1]))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"direction must be a non-zero finite vector; got {arr.tolist()} instead")
    return arr / norm


def left_normal(v: Vec) -> Vec:
    """``v`` turned 90° anticlockwise."""
    return np.array([-v[1], v[0]], dtype=float)


def right_normal(v: Vec) -> Vec:
    """``v`` turned 90° clockwise: outward when moving anticlockwise round an object."""
    return np.array([v[1], -v[0]], dtype=float)


def heading(v: Vec) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def triangle(origin: Sequence[float] | Vec, leg_mm: float) -> list[Vec]:
    """Three tap positions in a right-angled triangle: the corner, one leg along +x, one along +y
    (the authors' (−3, 0), (−2, 0), (−3, 1) for origin (−3, 0) and 1 mm legs)."""
    o = np.asarray(origin, dtype=float)
    return [o, o + np.array([leg_mm, 0.0]), o + np.array([0.0, leg_mm])]


def steepest_descent(points: Sequence[Vec], values: Sequence[float]) -> Vec:
    """Unit direction of greatest decrease of a plane fitted exactly through three (point, value) pairs."""
    p = np.asarray(points, dtype=float)
    d = np.asarray(values, dtype=float)
    a = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
    try:
        gx, gy, _ = np.linalg.solve(a, d)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"triangle points are collinear: {p.tolist()}") from exc
    return unit((-gx, -gy))


def line_positions(taps: int, half_width_mm: float, centre_mm: float = 0.0) -> np.ndarray:
    """Evenly spaced positions along a line: ``taps`` values over centre ± half width."""
    return centre_mm + np.linspace(-half_width_mm, half_width_mm, taps)


def extrapolate(previous: Vec, last: Vec, step_mm: float) -> tuple[Vec, Vec]:
    """Exploration (Algorithm 2): the direction through the last two edge points and the point one
    step beyond the last along it."""
    direction = unit(np.asarray(last, dtype=float) - np.asarray(previous, dtype=float))
    return np.asarray(last, dtype=float) + step_mm * direction, direction


def rotate(v: Vec, angle_rad: float) -> Vec:
    """``v`` turned anticlockwise by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]], dtype=float)


def extrapolate_arc(points: Sequence[Vec], step_mm: float, max_turn_rad: float) -> tuple[Vec, Vec]:
    """Exploration along the arc through the last three points: the next chord turns from the last one
    as the last turned from the one before (clipped to ±``max_turn_rad``)."""
    a, b, c = (np.asarray(p, dtype=float) for p in points[-3:])
    last, before = unit(c - b), unit(b - a)
    turn = math.remainder(heading(last) - heading(before), 2 * math.pi)
    direction = rotate(last, max(-max_turn_rad, min(max_turn_rad, turn)))
    return c + step_mm * direction, direction


def unwrap_to(angle: float, near: float) -> float:
    """``angle`` shifted by whole turns to lie within π of ``near`` (the sensor never spins a turn back)."""
    return near + math.remainder(angle - near, 2 * math.pi)


def loop_closed(edges: Sequence[Vec], start: Vec, step_mm: float, leave_steps: float) -> bool:
    """Algorithm 1's stop: the last edge point is within one step of the start, after the trace has
    been at least ``leave_steps`` steps away from it (so the start itself does not count)."""
    if len(edges) < 3:
        return False
    pts = np.asarray(edges, dtype=float)
    dist = np.hypot(*(pts - np.asarray(start, dtype=float)).T)
    return bool(dist[:-1].max() >= leave_steps * step_mm and dist[-1] <= step_mm)


def fit_line(points: np.ndarray) -> tuple[Vec, float]:
    """The straight line closest to ``points`` (k×2, k ≥ 3; total least squares): its unit direction and
    the standard deviation of its angle (rad), from the points' scatter about it."""
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred)
    direction = vt[0] / np.linalg.norm(vt[0])
    across, along = centred @ left_normal(direction), centred @ direction
    scatter = float(np.sum(across**2)) / max(len(points) - 2, 1)
    return direction, math.sqrt(scatter / max(float(np.sum(along**2)), 1e-12))


def distances_to_outline(points: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Shortest distance from each point to a closed polyline (the outline's last point joins its first)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    a = np.asarray(outline, dtype=float).reshape(-1, 2)
    b = np.roll(a, -1, axis=0)
    seg = b - a
    length2 = np.maximum((seg**2).sum(axis=1), 1e-18)
    rel = pts[:, None, :] - a[None, :, :]
    t = np.clip((rel * seg[None]).sum(axis=2) / length2[None], 0.0, 1.0)
    nearest = a[None] + t[..., None] * seg[None]
    return np.sqrt(((pts[:, None, :] - nearest) ** 2).sum(axis=2)).min(axis=1)


def inside_outline(points: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Whether each point lies inside a closed polyline (even-odd rule: a ray along +x crosses it an odd
    number of times)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    a = np.asarray(outline, dtype=float).reshape(-1, 2)
    b = np.roll(a, -1, axis=0)
    y = pts[:, 1:2]
    spans = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    rise = np.where(b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1])
    x_cross = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / rise[None]
    return np.asarray((spans & (pts[:, 0:1] < x_cross)).sum(axis=1) % 2 == 1)


def signed_distances_to_outline(points: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Distance from each point to a closed polyline, negative inside it: + is outside the object."""
    dist = distances_to_outline(points, outline)
    return np.where(inside_outline(points, outline), -dist, dist)
