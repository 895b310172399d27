"""Labelling r along a line: the edge is where taps are least dissimilar to the reference (paper eq. 3).

The Euclidean dissimilarity profile along the line is located below the tap spacing by a 1-D GP fitted
to that line alone (σf, l, σn by maximum likelihood on the standardised profile); the edge is the minimum
of its posterior mean between the neighbours of the least dissimilar tap. If that tap is the first or last
one the minimum is not bracketed by the line, and the estimate says so.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.kernel import Hyper
from edgetrace.services.model.objective import log_marginal_likelihood
from edgetrace.services.model.posterior import Posterior

_GRID = 64


@dataclass(frozen=True)
class EdgeEstimate:
    """Where along the line the edge is (mm, in the line's positions) and whether the line brackets it."""

    edge_mm: float
    bracketed: bool
    nearest_index: int
    dissimilarity: np.ndarray


def dissimilarity(taxels: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Euclidean distance of each tap (k×D) to the reference tap (D)."""
    return np.sqrt(np.sum((taxels - reference) ** 2, axis=1))


def locate_edge(taxels: np.ndarray, positions_mm: np.ndarray, reference: np.ndarray) -> EdgeEstimate:
    """The edge position along a line of taps with strictly increasing positions."""
    d = dissimilarity(taxels, reference)
    i = int(np.argmin(d))
    k = len(d)
    lo, hi = positions_mm[max(i - 1, 0)], positions_mm[min(i + 1, k - 1)]
    gp = fit_profile(positions_mm, d)
    grid = np.linspace(lo, hi, _GRID)
    j = int(np.argmin(gp.mean(grid)))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, _GRID - 1)]
    res = optimize.minimize_scalar(lambda p: float(gp.mean(np.array([p]))[0]), bounds=(a, b),
                                   method="bounded", options={"xatol": 1e-6 * (hi - lo)})
    return EdgeEstimate(float(res.x), 0 < i < k - 1, i, d)


def given_edge(edge_mm: float) -> Callable[[np.ndarray, np.ndarray, np.ndarray], EdgeEstimate]:
    """A labeller putting the edge at ``edge_mm`` along the line (the caller found it otherwise, e.g. by
    pin energy): bracketed when it lies between the first and last tap; the dissimilarity profile is
    still reported."""
    def label(taxels: np.ndarray, positions_mm: np.ndarray, reference: np.ndarray) -> EdgeEstimate:
        return EdgeEstimate(edge_mm, bool(positions_mm[0] < edge_mm < positions_mm[-1]),
                            int(np.argmin(np.abs(positions_mm - edge_mm))), dissimilarity(taxels, reference))
    return label


def known_edge(taxels: np.ndarray, r_mm: np.ndarray, reference: np.ndarray) -> EdgeEstimate:
    """The edge of a line whose r labels are known (taps at known offsets from it): at r = 0, bracketed
    when the labels change sign; the dissimilarity profile is still reported."""
    return EdgeEstimate(0.0, bool(r_mm[0] < 0.0 < r_mm[-1]), int(np.argmin(np.abs(r_mm))),
                        dissimilarity(taxels, reference))


@dataclass(frozen=True)
class ProfileGP:
    """A 1-D GP regression of a standardised dissimilarity profile over position (φ held at 0)."""

    posterior: Posterior

    def mean(self, points: np.ndarray) -> np.ndarray:
        return self.posterior.mean(np.column_stack([points, np.zeros_like(points)]))


def fit_profile(p: np.ndarray, d: np.ndarray) -> ProfileGP:
    """Fit σf, l and σn of a 1-D GP to the standardised profile d(p) by maximum likelihood."""
    scale = float(np.std(d)) or 1.0
    z = ((d - d.mean()) / scale)[:, None]
    x = np.column_stack([p, np.zeros_like(p)])
    data = Dataset(x, z, np.full(len(p), REFERENCE_LINE))
    spacing = float(np.min(np.diff(p)))
    span = float(p[-1] - p[0])

    def negative(params: np.ndarray) -> tuple[float, np.ndarray]:
        ev = log_marginal_likelihood(Hyper(params[0], params[1]), math.exp(params[2]), data)
        return -ev.value, -np.array([ev.grad_hyper[0], ev.grad_hyper[1], ev.grad_log_sigma_n])

    bounds = [(math.log(0.1), math.log(10.0)), (math.log(spacing / 2), math.log(2 * span)),
              (math.log(1e-3), math.log(1.0))]
    start = np.array([0.0, math.log(max(span / 4, spacing)), math.log(0.1)])
    res = optimize.minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds)
    return ProfileGP(Posterior.of(Hyper(res.x[0], res.x[1]), math.exp(res.x[2]), x, z[:, 0]))
