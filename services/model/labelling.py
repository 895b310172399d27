"""Adding a line of taps to the model (paper: Dissimilarity, Online Policies).

1. The edge along the line from the dissimilarity profile (dissimilarity.locate_edge); r = position − edge.
2. φ of the line (one value for all its taps): with θ and every other tap fixed, maximise the augmented
   likelihood L([Y; Y_new] | [X; X_new(ψ)]) = L(Y|X) + log p(Y_new | ψ, X, Y) over ψ — a grid, then a
   bounded Brent search between the grid neighbours of the best point. The first line searches ψ ≥ 0
   (the φ → −φ symmetry).
3. θ and every line's φ refitted from that warm start (gplvm.fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize

from services.model import gplvm
from services.model.dataset import Dataset
from services.model.dissimilarity import EdgeEstimate
from services.model.kernel import Hyper, cross
from services.model.objective import cholesky, covariance

PHI_GRID = 25
PHI_REACH = 3.0


@dataclass(frozen=True)
class Conditional:
    """The current model, factorised once for evaluating new lines against it: β = L⁻¹Y."""

    hyper: Hyper
    sigma_n: float
    x: np.ndarray
    chol: np.ndarray
    beta: np.ndarray

    @classmethod
    def of(cls, hyper: Hyper, sigma_n: float, data: Dataset) -> Conditional:
        chol, _ = cholesky(covariance(hyper, sigma_n, data.x))
        beta = linalg.solve_triangular(chol, data.y, lower=True, check_finite=False)
        return cls(hyper, sigma_n, data.x, chol, beta)

    def line_log_density(self, r_mm: np.ndarray, y: np.ndarray, psi: float) -> float:
        """log p(Y_new | X_new = (r, ψ), X, Y): the joint predictive density of a whole line."""
        xn = np.column_stack([r_mm, np.full(len(r_mm), psi)])
        a = linalg.solve_triangular(self.chol, cross(self.hyper, self.x, xn), lower=True, check_finite=False)
        cov = covariance(self.hyper, self.sigma_n, xn) - a.T @ a
        resid = y - a.T @ self.beta
        chol, _ = cholesky(cov)
        white = linalg.solve_triangular(chol, resid, lower=True, check_finite=False)
        k, d = y.shape
        logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
        return -0.5 * d * logdet - 0.5 * float(np.sum(white * white)) - 0.5 * d * k * math.log(2 * math.pi)


def search_phi(cond: Conditional, r_mm: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """ψ in [lo, hi] maximising the line's predictive density: grid, then bounded Brent around the best."""
    grid = np.linspace(lo, hi, PHI_GRID)
    values = np.array([cond.line_log_density(r_mm, y, float(g)) for g in grid])
    i = int(np.argmax(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, PHI_GRID - 1)]
    res = optimize.minimize_scalar(lambda p: -cond.line_log_density(r_mm, y, float(p)), bounds=(a, b),
                                   method="bounded", options={"xatol": 1e-4})
    return float(res.x) if -float(res.fun) >= values[i] else float(grid[i])


@dataclass(frozen=True)
class LabelledLine:
    """A labelled line merged into the model: the new data and the refit."""

    r_mm: np.ndarray
    phi_searched: float
    data: Dataset
    fit: gplvm.Fit


def add_line(
    data: Dataset, hyper: Hyper | None, line_phi: np.ndarray, sigma_n: float,
    taxels: np.ndarray, positions_mm: np.ndarray, edge: EdgeEstimate,
) -> LabelledLine:
    """Label ``taxels`` (r from ``edge``, φ by search) and refit θ and every φ with the line included."""
    r_mm = positions_mm - edge.edge_mm
    first = len(line_phi) == 0
    start = gplvm.initial_hyper(r_mm, taxels, sigma_n) if hyper is None or first else hyper
    seen = gplvm.tap_phi(data.line, line_phi)
    lo = 0.0 if first else max(float(seen.min()) - PHI_REACH, -gplvm.PHI_BOUND)
    hi = min(float(seen.max()) + PHI_REACH, gplvm.PHI_BOUND)
    psi = search_phi(Conditional.of(start, sigma_n, data), r_mm, taxels, lo, hi)
    line_id = np.full(len(r_mm), len(line_phi), dtype=np.int64)
    grown = data.appended(np.column_stack([r_mm, np.full(len(r_mm), psi)]), taxels, line_id)
    refit = gplvm.fit(grown, sigma_n, start, np.append(line_phi, psi))
    return LabelledLine(r_mm, psi, grown.with_phi(gplvm.tap_phi(grown.line, refit.line_phi)), refit)
