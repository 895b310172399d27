"""The one GP posterior type against a direct dense solve; a covariance it cannot factor is refused."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg

from edgetrace.services.model import objective
from edgetrace.services.model.kernel import Hyper, cross
from edgetrace.services.model.objective import NumericalError, covariance
from edgetrace.services.model.posterior import Posterior

HYPER = Hyper.of(2.5, 3.0, 0.8)
SIGMA_N = 1.03


def _inputs(seed: int, n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-10, 10, n), rng.choice([0.0, 0.7, -1.2], n)])
    return x, rng.normal(size=(n, 12)) * 2.0


def test_the_posterior_is_the_direct_solve() -> None:
    x, y = _inputs(seed=1)
    post = Posterior.of(HYPER, SIGMA_N, x, y)
    k = covariance(HYPER, SIGMA_N, x)
    np.testing.assert_allclose(post.chol @ post.chol.T, k, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(post.alpha, np.linalg.solve(k, y), rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(post.k_inv, np.linalg.inv(k), rtol=1e-9, atol=1e-11)
    assert post.jitter == 0.0
    points = np.column_stack([np.linspace(-8, 8, 7), np.full(7, 0.3)])
    k_star = cross(HYPER, points, x)
    np.testing.assert_allclose(post.mean(points), k_star @ np.linalg.solve(k, y), rtol=1e-9, atol=1e-11)
    v = post.whitened(k_star)
    quad = np.einsum("ij,ji->i", k_star, np.linalg.solve(k, k_star.T))
    np.testing.assert_allclose(np.sum(v * v, axis=0), quad, rtol=1e-9)


def test_one_output_column_is_a_vector_posterior() -> None:
    x, y = _inputs(seed=2, n=11)
    post = Posterior.of(HYPER, SIGMA_N, x, y[:, 0])
    assert post.alpha.shape == (11,)
    np.testing.assert_allclose(post.alpha, np.linalg.solve(covariance(HYPER, SIGMA_N, x), y[:, 0]), rtol=1e-9)


def test_a_covariance_that_cannot_be_factored_names_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """A kernel matrix is PSD and jitter makes it definite, so LAPACK refusing it every time is simulated."""
    def refuse(*_args: object, **_kwargs: object) -> np.ndarray:
        raise linalg.LinAlgError("leading minor not positive definite")

    monkeypatch.setattr(objective.linalg, "cholesky", refuse)
    x, y = _inputs(seed=3, n=5)
    hint = r"GP posterior of 5 inputs .*σf 2\.5, l_r 3 mm, l_φ 0\.8, σn 1\.03: .*jitter"
    with pytest.raises(NumericalError, match=hint):
        Posterior.of(HYPER, SIGMA_N, x, y)
