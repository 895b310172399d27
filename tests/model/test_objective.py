"""The log marginal likelihood (eq. 1) and every analytic gradient: finite differences, sklearn, GPy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgetrace.services.model.dataset import Dataset
from edgetrace.services.model.kernel import Hyper
from edgetrace.services.model.objective import cholesky, log_marginal_likelihood

SIGMA_N = 1.1
HYPER = Hyper.of(3.0, 4.0, 1.3)
REL = 1e-8


def _data(n: int, d: int, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-10, 10, n), rng.normal(size=n)])
    return Dataset(x, 3.0 * rng.normal(size=(n, d)), np.zeros(n, dtype=np.int64))


def _value(hyper: Hyper, sigma_n: float, data: Dataset, x: np.ndarray | None = None) -> float:
    if x is not None:
        data = Dataset(x, data.y, data.line)
    return log_marginal_likelihood(hyper, sigma_n, data).value


@pytest.mark.parametrize(("n", "d"), [(12, 254), (40, 7)])  # S = YYᵀ path (n < D) and the α path
def test_every_gradient_matches_central_differences(n: int, d: int) -> None:
    data = _data(n, d)
    ev = log_marginal_likelihood(HYPER, SIGMA_N, data)
    eps = 1e-5
    logs = np.array([HYPER.log_sigma_f, HYPER.log_l_r, HYPER.log_l_phi])
    for i in range(3):
        up, down = logs.copy(), logs.copy()
        up[i] += eps
        down[i] -= eps
        fd = (_value(Hyper(*up), SIGMA_N, data) - _value(Hyper(*down), SIGMA_N, data)) / (2 * eps)
        assert ev.grad_hyper[i] == pytest.approx(fd, rel=1e-6)
    up_n, down_n = SIGMA_N * math.exp(eps), SIGMA_N * math.exp(-eps)
    fd = (_value(HYPER, up_n, data) - _value(HYPER, down_n, data)) / (2 * eps)
    assert ev.grad_log_sigma_n == pytest.approx(fd, rel=1e-6)
    for i in range(n):
        for j in range(2):
            up, down = data.x.copy(), data.x.copy()
            up[i, j] += eps
            down[i, j] -= eps
            fd = (_value(HYPER, SIGMA_N, data, up) - _value(HYPER, SIGMA_N, data, down)) / (2 * eps)
            assert ev.grad_x[i, j] == pytest.approx(fd, rel=1e-5, abs=1e-6 * abs(ev.value))


def test_value_is_the_gaussian_density_of_eq_1() -> None:
    data = _data(6, 3)
    k = HYPER.sigma_f**2 * np.exp(-0.5 * (
        np.subtract.outer(data.x[:, 0], data.x[:, 0]) ** 2 / HYPER.l_r**2
        + np.subtract.outer(data.x[:, 1], data.x[:, 1]) ** 2 / HYPER.l_phi**2)) + SIGMA_N**2 * np.eye(6)
    _, logdet = np.linalg.slogdet(k)
    quad = np.trace(np.linalg.solve(k, data.y @ data.y.T))
    expected = -0.5 * 3 * logdet - 0.5 * quad - 0.5 * 3 * 6 * math.log(2 * math.pi)
    assert _value(HYPER, SIGMA_N, data) == pytest.approx(expected, rel=1e-12)


def test_matches_sklearn_value_and_gradients() -> None:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    data = _data(12, 254)
    kernel = ConstantKernel(HYPER.sigma_f**2) * RBF([HYPER.l_r, HYPER.l_phi])
    gpr = GaussianProcessRegressor(kernel, alpha=SIGMA_N**2, optimizer=None).fit(data.x, data.y)
    value, grad = gpr.log_marginal_likelihood(gpr.kernel_.theta, eval_gradient=True)
    ev = log_marginal_likelihood(HYPER, SIGMA_N, data)
    assert ev.value == pytest.approx(value, rel=REL)
    # sklearn's theta[0] is log σf², so ∂/∂log σf = 2 · g[0]
    np.testing.assert_allclose(ev.grad_hyper, [2 * grad[0], grad[1], grad[2]], rtol=REL)


def _gpy_kernel() -> object:
    import GPy

    return GPy.kern.RBF(2, variance=HYPER.sigma_f**2, lengthscale=[HYPER.l_r, HYPER.l_phi], ARD=True)


def test_matches_gpy_gpregression() -> None:
    import GPy

    data = _data(15, 254)
    # GPy adds a hidden 1e-8 jitter to the noise variance
    m = GPy.models.GPRegression(data.x, data.y, _gpy_kernel(), noise_var=SIGMA_N**2 - 1e-8)
    ev = log_marginal_likelihood(HYPER, SIGMA_N, data)
    assert ev.value == pytest.approx(float(m.log_likelihood()), rel=REL)
    var_grad = float(m.kern.variance.gradient[0])
    len_grad = np.asarray(m.kern.lengthscale.gradient)
    expected = [2 * HYPER.sigma_f**2 * var_grad, HYPER.l_r * len_grad[0], HYPER.l_phi * len_grad[1]]
    np.testing.assert_allclose(ev.grad_hyper, expected, rtol=REL)
    noise_grad = float(m.likelihood.variance.gradient[0])
    assert ev.grad_log_sigma_n == pytest.approx(2 * SIGMA_N**2 * noise_grad, rel=REL)


def test_matches_gpy_gplvm_latent_gradients_summed_per_line() -> None:
    import GPy

    data = _data(15, 254, seed=3)
    m = GPy.models.GPLVM(data.y, 2, X=data.x.copy(), kernel=_gpy_kernel())
    m.likelihood.variance = SIGMA_N**2 - 1e-8
    ev = log_marginal_likelihood(HYPER, SIGMA_N, data)
    assert ev.value == pytest.approx(float(m.log_likelihood()), rel=REL)
    gpy_grad = np.asarray(m.X.gradient)
    np.testing.assert_allclose(ev.grad_x, gpy_grad, rtol=1e-7, atol=REL * np.abs(gpy_grad).max())
    lines = np.repeat([0, 1, 2], 5)
    np.testing.assert_allclose(np.bincount(lines, weights=ev.grad_x[:, 1]),
                               np.bincount(lines, weights=gpy_grad[:, 1]), rtol=1e-7)


def test_cholesky_falls_back_to_jitter_on_a_singular_matrix() -> None:
    ones = np.ones((4, 4))
    chol, jitter = cholesky(ones)
    assert jitter > 0
    np.testing.assert_allclose(chol @ chol.T, ones + jitter * np.eye(4), atol=1e-12)
    assert cholesky(np.eye(3))[1] == 0.0
