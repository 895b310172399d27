"""The policy's plane geometry: directions, bootstrap gradient, extrapolation, stop test, distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgetrace.services.coordinator import geometry as geo


def test_normals_turn_a_quarter_each_way() -> None:
    t = np.array([0.0, 1.0])
    assert np.allclose(geo.left_normal(t), [-1.0, 0.0])
    assert np.allclose(geo.right_normal(t), [1.0, 0.0])
    assert geo.left_normal(geo.right_normal(t)) == pytest.approx(t)


def test_moving_anticlockwise_round_a_circle_has_the_outside_on_the_right() -> None:
    # at (R, 0) on a circle about the origin, anticlockwise is +y; outward is +x
    assert np.allclose(geo.right_normal(np.array([0.0, 1.0])), [1.0, 0.0])


def test_unit_refuses_a_zero_vector() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        geo.unit([0.0, 0.0])


def test_triangle_is_the_authors_for_their_offset() -> None:
    pts = geo.triangle((-3.0, 0.0), 1.0)
    assert np.allclose(pts, [[-3, 0], [-2, 0], [-3, 1]])


@pytest.mark.parametrize("angle_deg", [0, 37, 90, 181, -120])
def test_steepest_descent_of_a_plane_points_down_its_gradient(angle_deg: float) -> None:
    g = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    pts = geo.triangle((-3.0, 0.0), 1.0)
    values = [5.0 + 2.0 * float(np.dot(g, p)) for p in pts]
    assert geo.steepest_descent(pts, values) == pytest.approx(-g)


def test_steepest_descent_of_a_v_profile_points_at_its_valley() -> None:
    # dissimilarity grows with distance from the edge line x = 0: from x < 0 the descent is +x
    pts = geo.triangle((-3.0, 0.0), 1.0)
    values = [abs(p[0]) for p in pts]
    assert geo.steepest_descent(pts, values) == pytest.approx([1.0, 0.0])


def test_steepest_descent_refuses_collinear_points() -> None:
    with pytest.raises(ValueError, match="collinear"):
        geo.steepest_descent([np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0])], [1, 2, 3])


def test_line_positions_match_the_papers_spacings() -> None:
    for taps, spacing in ((21, 1.0), (11, 2.0), (6, 4.0)):
        pos = geo.line_positions(taps, 10.0)
        assert pos[0] == -10.0 and pos[-1] == 10.0
        assert np.allclose(np.diff(pos), spacing)
    assert geo.line_positions(3, 10.0, centre_mm=10.0).tolist() == [0.0, 10.0, 20.0]


def test_extrapolate_continues_the_last_two_points() -> None:
    point, direction = geo.extrapolate(np.array([0.0, 0.0]), np.array([3.0, 4.0]), 10.0)
    assert direction == pytest.approx([0.6, 0.8])
    assert point == pytest.approx([9.0, 12.0])


def test_unwrap_keeps_the_sensor_angle_continuous() -> None:
    assert geo.unwrap_to(-math.pi + 0.1, math.pi - 0.1) == pytest.approx(math.pi + 0.1)
    assert geo.unwrap_to(0.2, 4 * math.pi) == pytest.approx(4 * math.pi + 0.2)


def test_loop_closes_only_after_leaving_the_start() -> None:
    start = np.array([0.0, 0.0])
    near = [np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.array([2.0, 1.0])]
    assert not geo.loop_closed(near, start, 5.0, 2.0)
    circle = [np.array([50 * math.sin(a), 50 - 50 * math.cos(a)]) for a in np.linspace(0, 2 * math.pi, 60)]
    assert not geo.loop_closed(circle[:30], start, 5.0, 2.0)
    assert geo.loop_closed(circle, start, 5.0, 2.0)


def test_distance_to_a_closed_square_outline() -> None:
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    pts = np.array([[5, -1], [5, 5], [11, 11], [-2, 5], [3, 9.5]])
    assert geo.distances_to_outline(pts, square) == pytest.approx([1, 5, math.sqrt(2), 2, 0.5])


def test_distance_to_a_fine_circle_is_radial() -> None:
    a = np.linspace(0, 2 * math.pi, 2000, endpoint=False)
    circle = np.column_stack([53 * np.cos(a), 53 * np.sin(a)])
    pts = np.array([[54.0, 0.0], [0.0, 51.5], [-30.0, 40.0]])
    assert geo.distances_to_outline(pts, circle) == pytest.approx([1.0, 1.5, 3.0], abs=1e-3)


def test_signed_distances_are_negative_inside_the_outline_even_in_a_concave_notch() -> None:
    notched = np.array([[0, 0], [10, 0], [10, 10], [6, 10], [5, 4], [4, 10], [0, 10]], dtype=float)
    pts = np.array([[2.0, 5.0], [5.0, 8.0], [-1.0, 5.0], [5.0, 3.0], [12.0, 10.0]])
    assert geo.inside_outline(pts, notched).tolist() == [True, False, False, True, False]
    assert geo.signed_distances_to_outline(pts, notched) == pytest.approx(
        [-2.0, geo.distances_to_outline(pts[1:2], notched)[0], 1.0, -1.0, 2.0])


def test_arc_extrapolation_stays_on_a_circle() -> None:
    r, step = 50.0, 10.0
    dtheta = 2 * math.asin(step / (2 * r))
    pts = [np.array([r * math.cos(k * dtheta), r * math.sin(k * dtheta)]) for k in range(3)]
    point, direction = geo.extrapolate_arc(pts, step, math.radians(30))
    assert point == pytest.approx([r * math.cos(3 * dtheta), r * math.sin(3 * dtheta)])
    assert float(np.hypot(*direction)) == pytest.approx(1.0)
    clipped, _ = geo.extrapolate_arc(pts, step, math.radians(1))
    straight, _ = geo.extrapolate(pts[1], pts[2], step)
    assert np.linalg.norm(clipped - straight) < np.linalg.norm(point - straight)


def test_rotate_turns_anticlockwise() -> None:
    assert geo.rotate(np.array([1.0, 0.0]), math.pi / 2) == pytest.approx([0.0, 1.0])
