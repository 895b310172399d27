"""The fast φ search objective and the refit's Fisher matrix against their direct definitions."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.services.model import gplvm, labelling
from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.kernel import Hyper, cross
from edgetrace.services.model.objective import covariance, fisher_information, log_marginal_likelihood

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


def _dense_fisher(data: Dataset, m: int) -> np.ndarray:
    """(D/2) tr(K⁻¹ ∂_pK K⁻¹ ∂_qK) with every ∂K built in full."""
    x, line = data.x, data.line
    k_f = cross(HYPER, x, x)
    k_inv = np.linalg.inv(covariance(HYPER, SIGMA_N, x))
    e = -k_f * np.subtract.outer(x[:, 1], x[:, 1]) / HYPER.l_phi**2
    ders = [2.0 * k_f, k_f * np.subtract.outer(x[:, 0], x[:, 0]) ** 2 / HYPER.l_r**2]
    for g in range(m):
        pick = np.diag((line == g).astype(float))
        ders.append(pick @ e - e @ pick)
    return np.array([[0.5 * data.d * np.trace(k_inv @ a @ k_inv @ b) for b in ders] for a in ders])


def test_the_fisher_information_is_its_definition() -> None:
    data = _lines(seed=8)
    info = fisher_information(HYPER, SIGMA_N, data, data.line, 3)
    np.testing.assert_allclose(info, _dense_fisher(data, 3), rtol=1e-10, atol=1e-10 * np.abs(info).max())


def _drawn(seed: int) -> Dataset:
    """Lines whose taxels are drawn from the GP itself (so the information is the expected curvature)."""
    data = _lines(seed)
    rng = np.random.default_rng(seed + 100)
    y = np.linalg.cholesky(covariance(HYPER, SIGMA_N, data.x)) @ rng.normal(size=(data.n, 254))
    return Dataset(data.x, y, data.line)


def test_the_fisher_information_is_close_to_the_observed_curvature() -> None:
    data = _drawn(seed=9)
    objective = gplvm.FitObjective(data, SIGMA_N, 3)
    params = objective.start(HYPER, np.array([0.4, -0.7, 1.3]))
    hessian = np.empty((5, 5))
    for i in range(5):
        step = np.zeros(5)
        step[i] = 1e-5
        down, up = objective.value_grad(params - step)[1], objective.value_grad(params + step)[1]
        hessian[:, i] = (down - up) / 2e-5
    info = fisher_information(HYPER, SIGMA_N, data, data.line, 3)
    np.testing.assert_allclose(np.diag(info), np.diag(hessian), rtol=0.15)


def test_the_warm_refit_reaches_the_optimum_lbfgs_finds() -> None:
    data = _drawn(seed=10)
    start_phi = np.array([0.4, -0.7, 1.3]) + np.array([0.05, -0.1, 0.2])
    start = Hyper.of(2.2, 3.4)
    scored = gplvm.refit(data, SIGMA_N, start, start_phi)
    reference = gplvm.fit(data, SIGMA_N, start, start_phi)
    assert scored.log_likelihood >= reference.log_likelihood - 10 * gplvm.GAIN_TOL
    at = data.with_phi(gplvm.tap_phi(data.line, scored.line_phi))
    assert scored.log_likelihood == pytest.approx(log_marginal_likelihood(scored.hyper, SIGMA_N, at).value)
    np.testing.assert_allclose(scored.line_phi, reference.line_phi, atol=0.02)
    assert scored.hyper.sigma_f == pytest.approx(reference.hyper.sigma_f, rel=1e-2)
    assert scored.hyper.l_r == pytest.approx(reference.hyper.l_r, rel=1e-2)
