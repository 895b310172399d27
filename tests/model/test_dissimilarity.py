"""Labelling r: the edge found below the tap spacing on noisy profiles, and an unbracketed one reported."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.services.model.dissimilarity import dissimilarity, locate_edge
from edgetrace.services.model.synthetic import EdgeSensor

POSITIONS = np.linspace(-10, 10, 11)
SPACING = 2.0


def _profile_taxels(edge_mm: float, rng: np.random.Generator, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Taxels whose distance to a zero reference is a smooth V about ``edge_mm``, with noise."""
    d = np.sqrt(1.0 + 4.0 * (POSITIONS - edge_mm) ** 2) + rng.normal(0.0, noise, POSITIONS.size)
    taxels = np.zeros((POSITIONS.size, 254))
    taxels[:, 0] = d
    return taxels, np.zeros(254)


def test_a_known_minimum_is_found_below_the_tap_spacing_with_noise() -> None:
    rng = np.random.default_rng(0)
    errors = []
    for edge in rng.uniform(-6, 6, 20):
        taxels, ref = _profile_taxels(float(edge), rng, noise=0.3)
        est = locate_edge(taxels, POSITIONS, ref)
        assert est.bracketed
        errors.append(abs(est.edge_mm - edge))
    assert max(errors) < 0.5 * SPACING
    assert np.mean(errors) < 0.2 * SPACING


def test_edge_of_synthetic_taps_is_found_below_the_tap_spacing() -> None:
    sensor = EdgeSensor(noise_px=1.0, seed=4)
    ref = sensor.tap(0.0)
    errors = [abs(locate_edge(sensor.line(POSITIONS, e, 0.0), POSITIONS, ref).edge_mm - e)
              for e in (-3.3, -0.7, 1.1, 2.9, 5.5)]
    assert np.mean(errors) < 0.25 * SPACING


@pytest.mark.parametrize("edge", [-14.0, 13.0])
def test_an_unbracketed_minimum_is_reported(edge: float) -> None:
    taxels, ref = _profile_taxels(edge, np.random.default_rng(1), noise=0.1)
    est = locate_edge(taxels, POSITIONS, ref)
    assert not est.bracketed
    assert est.nearest_index in (0, POSITIONS.size - 1)
    assert POSITIONS[0] <= est.edge_mm <= POSITIONS[-1]


def test_dissimilarity_is_euclidean() -> None:
    a = np.array([[3.0, 4.0], [0.0, 0.0]])
    np.testing.assert_allclose(dissimilarity(a, np.zeros(2)), [5.0, 0.0])
