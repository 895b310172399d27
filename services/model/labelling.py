"""Adding a line of taps to the model (paper: Dissimilarity, Online Policies).

1. The edge along the line from the dissimilarity profile (dissimilarity.locate_edge); r = position − edge.
2. φ of the line (one value for all its taps): with θ and every other tap fixed, maximise the augmented
   likelihood L([Y; Y_new] | [X; X_new(ψ)]) = L(Y|X) + log p(Y_new | ψ, X, Y) over ψ — a grid, then a
   bounded Brent search between the grid neighbours of the best point. The first line searches ψ ≥ 0
   (the φ → −φ symmetry). The density uses the current revision's K⁻¹ and α (nothing is refactored)
   and is a precomputed bilinear form in ψ (LineDensity), so each ψ costs O(G²k²), not O(n²k + nkD).
3. θ and every line's φ refitted from that warm start (gplvm.refit: quasi-Newton from the Fisher
   information, L-BFGS-B as its fallback).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize

from edgetrace.services.model import gplvm
from edgetrace.services.model.dataset import Dataset
from edgetrace.services.model.dissimilarity import EdgeEstimate
from edgetrace.services.model.kernel import Hyper, cross
from edgetrace.services.model.objective import NumericalError, cholesky, covariance
from edgetrace.services.model.posterior import Posterior
from edgetrace.services.model.predict import Predictor

PHI_GRID = 25
PHI_REACH = 3.0


@dataclass(frozen=True)
class Conditional:
    """The current model's GP posterior (α = K⁻¹Y, K⁻¹), for evaluating new lines against it; taken from
    the live revision's Predictor when it is of the same θ and taps, so nothing is refactored."""

    posterior: Posterior

    @classmethod
    def of(cls, hyper: Hyper, sigma_n: float, data: Dataset) -> Conditional:
        return cls(Posterior.of(hyper, sigma_n, data.x, data.y))

    @classmethod
    def of_predictor(cls, predictor: Predictor) -> Conditional:
        return cls(predictor.posterior)

    def line_log_density(self, r_mm: np.ndarray, y: np.ndarray, psi: float) -> float:
        """log p(Y_new | X_new = (r, ψ), X, Y): the joint predictive density of a whole line (direct)."""
        post = self.posterior
        xn = np.column_stack([r_mm, np.full(len(r_mm), psi)])
        p = cross(post.hyper, post.x, xn)
        cov = covariance(post.hyper, post.sigma_n, xn) - p.T @ (post.k_inv @ p)
        resid = y - p.T @ post.alpha
        return _gaussian(cov, resid @ resid.T, y.shape[1])

    def line(self, r_mm: np.ndarray, y: np.ndarray) -> LineDensity:
        """``line_log_density`` of this line as a function of ψ alone, with everything else precomputed."""
        return LineDensity.of(self, r_mm, y)


@dataclass(frozen=True)
class LineDensity:
    """log p(Y_new | ψ) of one new line at O(G²k²) per ψ (G = distinct φ values in the model, k taps).

    Every tap of a line shares its φ, so K_f(X, X_new(ψ)) = diag(b(ψ)) A with A the r part and
    b_i = exp(−½(φ_i − ψ)²/l_φ²) constant over each group of taps with one φ. The conditional covariance
    C = K_new − Σ_gh b_g b_h A_gᵀ K⁻¹_gh A_h and the residual scatter RRᵀ (R = Y_new − Σ_g b_g A_gᵀ α_g)
    are then fixed bilinear forms in b, whose k×k blocks are computed once per line."""

    d: int
    phi: np.ndarray
    l_phi: float
    k_new: np.ndarray
    scatter: np.ndarray
    forms: np.ndarray
    cross_mean: np.ndarray

    @classmethod
    def of(cls, cond: Conditional, r_mm: np.ndarray, y: np.ndarray) -> LineDensity:
        post = cond.posterior
        phi, group = np.unique(post.x[:, 1], return_inverse=True)
        order = np.argsort(group, kind="stable")
        bounds = np.searchsorted(group[order], np.arange(len(phi) + 1))
        spans = [slice(int(lo), int(hi)) for lo, hi in itertools.pairwise(bounds)]
        xn = np.column_stack([r_mm, np.zeros_like(r_mm)])
        a = cross(post.hyper, np.column_stack([post.x[order, 0], np.zeros(len(order))]), xn)
        k_inv = post.k_inv[np.ix_(order, order)]
        k_inv_a = np.hstack([k_inv[:, s] @ a[s] for s in spans])          # n × Gk: K⁻¹ Â
        quad = np.vstack([a[s].T @ k_inv_a[s] for s in spans])            # Gk × Gk: Âᵀ K⁻¹ Â
        means = np.vstack([a[s].T @ post.alpha[order[s]] for s in spans])  # Gk × D: Âᵀ α
        g, k = len(phi), len(r_mm)

        def by_pair(m: np.ndarray) -> np.ndarray:  # Gk × Gk → k² × G² (row (i, j), column (g, h))
            return m.reshape(g, k, g, k).transpose(1, 3, 0, 2).reshape(k * k, g * g)

        forms = np.vstack([by_pair(quad), by_pair(means @ means.T)])
        cross_mean = (y @ means.T).reshape(k, g, k).transpose(0, 2, 1).reshape(k * k, g)
        return cls(y.shape[1], phi, post.hyper.l_phi, covariance(post.hyper, post.sigma_n, xn), y @ y.T,
                   forms, cross_mean)

    def __call__(self, psi: float) -> float:
        b = np.exp(-0.5 * ((self.phi - psi) / self.l_phi) ** 2)
        k = self.k_new.shape[0]
        quad, mean_sq = (self.forms @ np.outer(b, b).ravel()).reshape(2, k, k)
        cross_mean = (self.cross_mean @ b).reshape(k, k)
        return _gaussian(self.k_new - quad, self.scatter - cross_mean - cross_mean.T + mean_sq, self.d)


def _gaussian(cov: np.ndarray, scatter: np.ndarray, d: int) -> float:
    """log N of d independent k-vectors with covariance ``cov`` (k×k) and scatter matrix RRᵀ (k×k)."""
    chol, _ = cholesky(cov)
    k = cov.shape[0]
    logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
    solved, info = linalg.lapack.dpotrs(chol, scatter, lower=1)
    if info != 0:
        raise NumericalError(f"solving with the line covariance failed (LAPACK potrs info={info})")
    return -0.5 * d * logdet - 0.5 * float(np.trace(solved)) - 0.5 * d * k * math.log(2 * math.pi)


def search_phi(cond: Conditional, r_mm: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """ψ in [lo, hi] maximising the line's predictive density: grid, then bounded Brent around the best."""
    density = cond.line(r_mm, y)
    grid = np.linspace(lo, hi, PHI_GRID)
    values = np.array([density(float(g)) for g in grid])
    i = int(np.argmax(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, PHI_GRID - 1)]
    res = optimize.minimize_scalar(lambda p: -density(float(p)), bounds=(a, b),
                                   method="bounded", options={"xatol": 1e-4})
    return float(res.x) if -float(res.fun) >= values[i] else float(grid[i])


@dataclass(frozen=True)
class LabelledLine:
    """A labelled line merged into the model: the new data and the refit."""

    r_mm: np.ndarray
    data: Dataset
    fit: gplvm.Fit


def add_line(
    data: Dataset, hyper: Hyper | None, line_phi: np.ndarray, sigma_n: float,
    taxels: np.ndarray, positions_mm: np.ndarray, edge: EdgeEstimate, predictor: Predictor | None = None,
) -> LabelledLine:
    """Label ``taxels`` (r from ``edge``, φ by search) and refit θ and every φ with the line included;
    ``predictor`` (the current revision's) lends its K⁻¹ and α to the φ search."""
    r_mm = positions_mm - edge.edge_mm
    first = len(line_phi) == 0
    start = gplvm.initial_hyper(r_mm, taxels, sigma_n) if hyper is None or first else hyper
    seen = gplvm.tap_phi(data.line, line_phi)
    lo = 0.0 if first else max(float(seen.min()) - PHI_REACH, -gplvm.PHI_BOUND)
    hi = min(float(seen.max()) + PHI_REACH, gplvm.PHI_BOUND)
    if predictor is not None and predictor.hyper == start and predictor.posterior.x is data.x:
        cond = Conditional.of_predictor(predictor)
    else:
        cond = Conditional.of(start, sigma_n, data)
    psi = search_phi(cond, r_mm, taxels, lo, hi)
    line_id = np.full(len(r_mm), len(line_phi), dtype=np.int64)
    grown = data.appended(np.column_stack([r_mm, np.full(len(r_mm), psi)]), taxels, line_id)
    refit = gplvm.refit(grown, sigma_n, start, np.append(line_phi, psi))
    return LabelledLine(r_mm, grown.with_phi(gplvm.tap_phi(grown.line, refit.line_phi)), refit)
