"""Inferring (r, φ) of a new tap: the maximum of its exact predictive density under the fitted model.

With θ and X fixed, maximising the augmented likelihood over x* is maximising
    log p(y* | x*) = −(D/2) log(2π s²) − ‖y* − μ‖² / (2 s²),   μ = αᵀk*,  s² = σf² − k*ᵀK⁻¹k* + σn²
at O(nD) per evaluation. Start from the best point of a fixed grid (r over ±range, φ over the range seen
± 1, whose μ and s² are precomputed per model revision), then bounded L-BFGS-B with the analytic gradient.
The r uncertainty is from the curvature: sd = √(H⁻¹)_rr of the negative log density at the optimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from edgetrace.services.model.dataset import Dataset
from edgetrace.services.model.kernel import Hyper, cross, cross_vector
from edgetrace.services.model.posterior import Posterior

GRID_R_STEP_MM = 1.0
GRID_PHI = 9
PHI_MARGIN = 1.0
_HESSIAN_STEP = 1e-4


@dataclass(frozen=True)
class Estimate:
    """An inferred input of one tap: r (mm), φ, the r standard deviation (mm) and the log density there."""

    r_mm: float
    phi: float
    r_sd_mm: float
    log_density: float


@dataclass(frozen=True)
class Predictor:
    """What prediction needs from one model revision, computed once (immutable, shared by threads): the
    revision's GP posterior and the starting grid's predictive mean and variance."""

    posterior: Posterior
    bounds: tuple[tuple[float, float], tuple[float, float]]
    grid: np.ndarray
    grid_mu: np.ndarray
    grid_mu_sq: np.ndarray
    grid_s2: np.ndarray

    @classmethod
    def build(cls, hyper: Hyper, sigma_n: float, data: Dataset, r_range_mm: float) -> Predictor:
        post = Posterior.of(hyper, sigma_n, data.x, data.y)
        lo, hi = float(data.x[:, 1].min()) - PHI_MARGIN, float(data.x[:, 1].max()) + PHI_MARGIN
        bounds = ((-r_range_mm, r_range_mm), (lo, hi))
        steps = round(2 * r_range_mm / GRID_R_STEP_MM) + 1
        rr, pp = np.meshgrid(np.linspace(-r_range_mm, r_range_mm, steps), np.linspace(lo, hi, GRID_PHI))
        grid = np.column_stack([rr.ravel(), pp.ravel()])
        kg = cross(hyper, grid, data.x)
        v = post.whitened(kg)
        grid_mu = kg @ post.alpha
        grid_s2 = hyper.sigma_f**2 + sigma_n**2 - np.sum(v * v, axis=0)
        return cls(post, bounds, grid, grid_mu, np.sum(grid_mu * grid_mu, axis=1),
                   np.maximum(grid_s2, sigma_n**2))

    @property
    def hyper(self) -> Hyper:
        return self.posterior.hyper

    def log_density(self, point: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
        """log p(y | x* = point) and its gradient in (r, φ)."""
        post = self.posterior
        hyper, x, alpha, sigma_n = post.hyper, post.x, post.alpha, post.sigma_n
        k = cross_vector(hyper, x, point)
        dk = k[:, None] * (x - point) / np.array([hyper.l_r, hyper.l_phi]) ** 2
        resid = y - k @ alpha
        v = post.k_inv @ k
        s2 = max(hyper.sigma_f**2 + sigma_n**2 - float(k @ v), sigma_n**2)
        q = float(resid @ resid)
        ds2 = -2.0 * (v @ dk)
        dq = -2.0 * ((alpha @ resid) @ dk)
        d = y.shape[0]
        value = -0.5 * d * math.log(2 * math.pi * s2) - 0.5 * q / s2
        grad = -0.5 * d * ds2 / s2 - 0.5 * dq / s2 + 0.5 * q * ds2 / s2**2
        return value, grad

    def grid_start(self, y: np.ndarray) -> np.ndarray:
        """Rows of ``y`` (m×D) → the best grid point of each (m×2)."""
        q = np.sum(y * y, axis=1)[:, None] - 2.0 * y @ self.grid_mu.T + self.grid_mu_sq[None, :]
        dens = -0.5 * y.shape[1] * np.log(self.grid_s2)[None, :] - 0.5 * q / self.grid_s2[None, :]
        return self.grid[np.argmax(dens, axis=1)]

    def estimate(self, y: np.ndarray, start: np.ndarray | None = None) -> Estimate:
        """(r, φ) maximising the predictive density of one tap ``y`` (D)."""
        x0 = self.grid_start(y[None, :])[0] if start is None else start
        res = optimize.minimize(lambda p: _negate(self.log_density(p, y)), x0, jac=True, method="L-BFGS-B",
                                bounds=self.bounds)
        best = np.asarray(res.x, dtype=np.float64)
        return Estimate(float(best[0]), float(best[1]), self._r_sd(best, y), -float(res.fun))

    def estimate_batch(self, y: np.ndarray) -> list[Estimate]:
        """``estimate`` for every row of ``y`` (m×D), with the grid step done as one matrix product."""
        starts = self.grid_start(y)
        return [self.estimate(row, start) for row, start in zip(y, starts, strict=True)]

    def _r_sd(self, point: np.ndarray, y: np.ndarray) -> float:
        """√(H⁻¹)_rr from a central difference of the analytic gradient; the range width if H is not PD."""
        h = np.empty((2, 2))
        for j, step in enumerate(_HESSIAN_STEP * np.array([self.hyper.l_r, self.hyper.l_phi])):
            e = np.zeros(2)
            e[j] = step
            h[:, j] = -(self.log_density(point + e, y)[1] - self.log_density(point - e, y)[1]) / (2 * step)
        h = 0.5 * (h + h.T)
        if np.all(np.linalg.eigvalsh(h) > 0):
            return math.sqrt(float(np.linalg.inv(h)[0, 0]))
        if h[0, 0] > 0:
            return 1.0 / math.sqrt(h[0, 0])
        return float(self.bounds[0][1] - self.bounds[0][0])


def _negate(value_grad: tuple[float, np.ndarray]) -> tuple[float, np.ndarray]:
    return -value_grad[0], -value_grad[1]
