"""The fast φ search objective and the refit's Fisher matrix against their direct definitions."""

from __future__ import annotations

import numpy as np
import pytest

from services.model import labelling
from services.model.dataset import REFERENCE_LINE, Dataset
from services.model.kernel import Hyper

HYPER = Hyper.of(2.5, 3.0)
SIGMA_N = 1.03


def _lines(seed: int, phis: tuple[float, ...] = (0.4, -0.7, 1.3)) -> Dataset:
    """A reference tap and lines of 7 taps (each line one φ), with random taxels."""
    rng = np.random.default_rng(seed)
    r = np.linspace(-6.0, 6.0, 7)
    x = np.vstack([[0.0, 0.0]] + [np.column_stack([r + rng.normal(0, 0.3, 7), np.full(7, p)]) for p in phis])
    line = np.concatenate([[REFERENCE_LINE], np.repeat(np.arange(len(phis)), 7)])
    return Dataset(x, rng.normal(size=(len(x), 254)) * 2.0, line)


@pytest.mark.parametrize("psi", [-2.5, -0.7, 0.0, 0.35, 2.0])
def test_the_precomputed_line_density_is_the_direct_one(psi: float) -> None:
    data = _lines(seed=4)
    cond = labelling.Conditional.of(HYPER, SIGMA_N, data)
    rng = np.random.default_rng(5)
    r, y = np.linspace(-5.0, 5.0, 9), rng.normal(size=(9, 254)) * 2.0
    direct = cond.line_log_density(r, y, psi)
    assert cond.line(r, y)(psi) == pytest.approx(direct, rel=1e-11)


def test_lines_sharing_a_phi_are_one_group() -> None:
    data = _lines(seed=6, phis=(0.5, 0.5, 0.0))
    cond = labelling.Conditional.of(HYPER, SIGMA_N, data)
    rng = np.random.default_rng(7)
    r, y = np.linspace(-4.0, 4.0, 5), rng.normal(size=(5, 254))
    density = cond.line(r, y)
    assert len(density.phi) == 2
    assert density(0.2) == pytest.approx(cond.line_log_density(r, y, 0.2), rel=1e-11)
