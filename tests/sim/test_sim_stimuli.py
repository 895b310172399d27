"""Built-in stimuli are placed by the convention; bad user stimuli are refused naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as PolyPath

from shared.errors import ConfigError
from sim import stimuli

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
