"""Built-in stimuli are placed by the convention; bad user stimuli are refused naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as PolyPath

from edgetrace.shared.errors import ConfigError
from edgetrace.sim import stimuli

GOOD = {"name": "tri", "outline_mm": [[0, 0], [40, 0], [0, 30]]}


@pytest.mark.parametrize("name", ["circle", "flower", "foam_brick", "banana"])
def test_built_ins_follow_the_placement_convention(name: str) -> None:
    st = stimuli.load(name)
    out = st.outline_mm
    assert np.allclose(out[0], 0.0, atol=1e-9)
    tangent = out[1] - out[0]
    assert tangent[1] > 0 and abs(tangent[0]) < 0.2 * tangent[1]  # CCW runs along +y at the start
    assert PolyPath(out).contains_point((-1.0, 0.0)) and not PolyPath(out).contains_point((1.0, 0.0))
    assert stimuli._area(out) > 0


def test_built_in_sizes() -> None:
    circle = stimuli.load("circle").outline_mm
    assert np.ptp(circle[:, 0]) == pytest.approx(106.0, abs=0.5)
    flower = stimuli.load("flower").outline_mm
    across = 2 * np.linalg.norm(flower - flower.mean(axis=0), axis=1).max()
    assert 105 < across < 115
    brick = stimuli.load("foam_brick")
    assert sorted(np.ptp(brick.outline_mm, axis=0).round(1).tolist()) == [50.0, 75.0] and brick.compliance > 0
    banana = stimuli.load("banana").outline_mm
    assert 165 < np.ptp(banana, axis=0).max() < 195


def test_flower_has_both_curvatures_with_tight_radius() -> None:
    out = stimuli.load("flower").outline_mm
    d1 = (np.roll(out, -1, 0) - np.roll(out, 1, 0)) / 2
    d2 = np.roll(out, -1, 0) - 2 * out + np.roll(out, 1, 0)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    assert kappa.min() < 0 < kappa.max()
    assert 10.0 <= 1 / np.abs(kappa).max() <= 15.0


def test_user_stimulus_defaults_and_start(tmp_path: Path) -> None:
    path = tmp_path / "tri.json"
    path.write_text(json.dumps({**GOOD, "start_mm": [20, 0]}))
    st = stimuli.load(path)
    assert (st.height_mm, st.edge_radius_mm, st.compliance) == (10.0, 0.5, 0.0)
    assert np.allclose(st.outline_mm[0], 0) and len(st.outline_mm) == 4


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"outline_mm": [[0, 0], [1, 0], [0, 1]]}, "name"),
        ({"name": "x"}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], [40, 0]]}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], [40, 40], [40, 0], [0, 40]]}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], [0, 30], [40, 0]]}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], [40, 0], [80, 0]]}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], [40, 0], [40, 0], [0, 30]]}, "outline_mm"),
        ({**GOOD, "outline_mm": [[0, 0], ["a", 0], [0, 30]]}, "outline_mm"),
        ({**GOOD, "height_mm": -1}, "height_mm"),
        ({**GOOD, "height_mm": "10"}, "height_mm"),
        ({**GOOD, "compliance": 1.5}, "compliance"),
        ({**GOOD, "edge_radius_mm": 20}, "edge_radius_mm"),
        ({**GOOD, "start_mm": [100, 100]}, "start_mm"),
        ({**GOOD, "colour": "red"}, "colour"),
    ],
)
def test_bad_stimulus_is_refused_naming_the_field(tmp_path: Path, doc: dict, field: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError) as err:
        stimuli.load(path)
    assert err.value.field == field
    assert str(path) in err.value.message


def test_unreadable_or_unknown_stimulus(tmp_path: Path) -> None:
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        stimuli.load(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        stimuli.load(tmp_path / "missing.json")
    with pytest.raises(ConfigError, match="built-ins"):
        stimuli.load("octopus")


HEXAGON = (40.0 * np.c_[np.cos(np.radians(np.arange(0, 360, 60))), np.sin(np.radians(np.arange(0, 360, 60)))])


@pytest.mark.parametrize("vertex", range(6))
def test_a_start_on_any_vertex_starts_there(vertex: int) -> None:
    """Every vertex, the first or not, is a valid start (it crashed with RecursionError): the outline
    keeps its vertices, starts at that one, and leaves it along the bisector of its two edges."""
    doc = {"name": "hex", "outline_mm": HEXAGON.tolist(), "start_mm": HEXAGON[vertex].tolist()}
    st = stimuli.from_dict(doc)
    out = st.outline_mm
    assert len(out) == 6 and np.allclose(out[0], 0.0, atol=1e-9)
    assert np.allclose(st.to_native(out[:1]), HEXAGON[vertex], atol=1e-9)
    assert np.isclose(np.linalg.norm(out[1]), np.linalg.norm(out[-1]))  # symmetric about the +y tangent
    assert out[1][1] > 0 and out[-1][1] < 0


def test_a_start_projected_onto_a_vertex_from_either_edge() -> None:
    for nudge in ([0.3, 0.2], [-0.2, 0.3], [0.0, 0.0]):
        start = HEXAGON[2] + np.array(nudge)
        st = stimuli.from_dict({"name": "hex", "outline_mm": HEXAGON.tolist(), "start_mm": start.tolist()})
        assert len(st.outline_mm) in (6, 7)


def _rounded_square(side: float, radius: float) -> np.ndarray:
    h = side / 2 - radius
    pts = []
    for (cx, cy), a0 in zip([(h, h), (-h, h), (-h, -h), (h, -h)], (0, 90, 180, 270), strict=True):
        for a in np.radians(np.arange(a0, a0 + 90, 5)):
            pts.append([cx + radius * np.cos(a), cy + radius * np.sin(a)])
    return np.array(pts)


@pytest.mark.parametrize(
    ("outline", "expected"),
    [
        ([[0, 0], [40, 0], [0, 30]], [20.0, 15.0]),  # the middle of the longest side, not vertex 0
        (HEXAGON.tolist(), None),  # some side's middle
        (_rounded_square(60, 5).tolist(), None),
    ],
    ids=["triangle", "hexagon", "rounded square"],
)
def test_without_start_mm_the_start_is_mid_way_along_a_straight_stretch(outline, expected) -> None:
    outline = np.asarray(outline, dtype=float)
    start = stimuli.default_start(outline)
    corners = np.linalg.norm(outline - start, axis=1).min()
    assert corners > 12.0  # far from every vertex (the rounded square's arcs count as its corners)
    if expected is not None:
        assert np.allclose(start, expected, atol=0.5)
    st = stimuli.from_dict({"name": "user", "outline_mm": outline.tolist()})
    assert np.allclose(st.to_native(np.zeros((1, 2))), start, atol=1e-9)


def test_a_disc_without_start_mm_starts_on_its_rim() -> None:
    a = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    disc = 20.0 * np.c_[np.cos(a), np.sin(a)]
    assert np.linalg.norm(stimuli.default_start(disc)) == pytest.approx(20.0, abs=1e-6)
