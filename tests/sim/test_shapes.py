"""The shape family: every draw valid and placed by the convention; starts of each kind; loaded by name."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.path import Path as PolyPath

from edgetrace.shared.errors import ConfigError
from edgetrace.sim import shapes, stimuli
from edgetrace.sim.service import parse_stimulus

SEEDS = range(40)


def _perimeter(outline: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.roll(outline, -1, axis=0) - outline, axis=1)))


@pytest.mark.parametrize("kind", ["star", "polygon", "shape"])
def test_every_draw_is_valid_and_placed(kind: str) -> None:
    for seed in SEEDS:
        st = stimuli.load(f"{kind}:{seed}")
        out = st.outline_mm
        stimuli.check_outline(out)  # simple, counter-clockwise, not degenerate
        assert np.allclose(out[0], 0.0, atol=1e-9)
        assert PolyPath(out).contains_point((-0.5, 0.0)) or st.info["start"] == "vertex"
        assert np.abs(out).max() <= shapes.REACH_MM + 1e-6  # the sensor round it stays in the workspace
        assert shapes.PERIMETER_MM[0] <= _perimeter(out) <= shapes.PERIMETER_MM[1]
        assert 5 <= st.height_mm <= 30 and 0 <= st.edge_radius_mm <= 3 and 0 <= st.compliance <= 0.8
        assert st.info["family"] in ("star", "polygon") and st.info["seed"] == seed


def test_same_seed_same_shape_and_the_family_spans_what_it_should() -> None:
    a, b = stimuli.load("polygon:5"), stimuli.load("polygon:5")
    assert np.array_equal(a.outline_mm, b.outline_mm) and a.info == b.info
    polys = [shapes.polygon(seed) for seed in range(60)]
    corners = np.concatenate([np.array(p.info["corners_deg"]) for p in polys])
    convex = corners[corners < 180]
    assert convex.min() >= 60 and convex.max() <= 160 and convex.min() < 70
    assert any((np.array(p.info["corners_deg"]) > 180).any() for p in polys)  # concave stretches
    stars = [shapes.star(seed) for seed in range(30)]
    assert {p.info["start"] for p in polys} == {p.info["start"] for p in stars} == set(shapes.STARTS)
    for st in stars:
        edges = np.linalg.norm(np.roll(st.outline_mm, -1, axis=0) - st.outline_mm, axis=1)
        assert edges.max() < 1.0  # smooth: densely sampled
    assert len({p.info["family"] for p in shapes.family(range(20))}) == 2


def test_polygon_edges_are_long_enough_for_5_mm_steps() -> None:
    for seed in SEEDS:
        out = shapes.polygon(seed).outline_mm
        edges = np.linalg.norm(np.roll(out, -1, axis=0) - out, axis=1)
        # the start may split one edge in two; every other edge is at least three 5 mm steps
        assert np.sort(edges)[2:].min() >= shapes.MIN_EDGE_MM - 1e-9


def test_forced_starts() -> None:
    vertex = stimuli.load("polygon:3@vertex")
    corners = np.array(vertex.info["corners_deg"])
    # started at the sharpest convex corner: the outline turns there by 180° minus that corner
    out = vertex.outline_mm
    e_in, e_out = out[0] - out[-1], out[1] - out[0]
    cross = e_in[0] * e_out[1] - e_in[1] * e_out[0]
    turn = np.degrees(np.arctan2(cross, np.dot(e_in, e_out)))
    assert turn == pytest.approx(180 - corners[corners < 180].min(), abs=1e-6)
    mid = stimuli.load("polygon:3@mid").outline_mm
    assert np.linalg.norm(mid[1]) == pytest.approx(np.linalg.norm(mid[-1] - mid[0]), rel=1e-6)
    concave = next(s for s in (shapes.star(seed, "concave") for seed in range(5, 40))
                   if s.info["start"] == "concave")
    # inside a concave stretch the outline bends towards free space (+x) on both sides of the start
    assert concave.outline_mm[8][0] > 0 and concave.outline_mm[-8][0] > 0
    with pytest.raises(ConfigError, match="no concave corner"):
        stimuli.load("polygon:3@concave")


@pytest.mark.parametrize("spec", ["star:", "polygon:1.5", "shape:-2", "star:1@corner", "blob:3"])
def test_malformed_procedural_names_are_refused(spec: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_stimulus(spec)
    assert err.value.field == "stimulus"
    assert not shapes.is_spec(spec)


def test_the_service_parser_loads_procedural_shapes() -> None:
    st = parse_stimulus(" star:12 ")
    assert st is not None and st.name == "star-12" and st.info["family"] == "star"
