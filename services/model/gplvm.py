"""Fitting the GP-LVM: θ = (σf, l_r) and one latent φ per line of taps, warm-started by L-BFGS-B.

Identifiability (the choice made here): K depends on φ only through φ/l_φ, so while every line's φ is
free l_φ is redundant. We FIX l_φ = 1 — φ is measured in units of its own length scale — rather than
put an N(0, 1) prior on φ, so the likelihood optimised is exactly the paper's eq. 1. Translation of φ is
removed by fixing the reference tap at φ = 0; the reflection φ → −φ (a true symmetry) is removed by
searching the first line's φ over φ ≥ 0 only (see labelling). σn is fixed per model, never fitted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from services.model.dataset import REFERENCE_LINE, Dataset
from services.model.kernel import Hyper
from services.model.objective import log_marginal_likelihood

FIXED_LOG_L_PHI = 0.0
PHI_BOUND = 10.0
LOG_SIGMA_F_BOUNDS = (math.log(1e-3), math.log(1e4))
LOG_L_R_BOUNDS = (math.log(0.2), math.log(200.0))
MAX_ITER = 60
# stop when L changes by < 1e-8 relative: far below any difference that matters (L ~ 1e4-1e6 nats)
FTOL = 1e-8


@dataclass(frozen=True)
class Fit:
    """A fitted θ and line φ values, with the log likelihood reached."""

    hyper: Hyper
    line_phi: np.ndarray
    log_likelihood: float
    evaluations: int


def tap_phi(line: np.ndarray, line_phi: np.ndarray) -> np.ndarray:
    """φ of every tap: its line's φ, or 0 for the reference."""
    phi = np.zeros(line.shape[0])
    on_line = line != REFERENCE_LINE
    phi[on_line] = line_phi[line[on_line]]
    return phi


def initial_hyper(r_mm: np.ndarray, y: np.ndarray, sigma_n: float) -> Hyper:
    """θ fitted to one line alone (φ constant there), from σf = rms taxel and l_r = a quarter of the span."""
    sigma_f = max(float(np.sqrt(np.mean(y * y))), 1e-2)
    l_r = max(float(np.ptp(r_mm)) / 4.0, 1.0)
    data = Dataset(np.column_stack([r_mm, np.zeros_like(r_mm)]), y, np.full(len(r_mm), REFERENCE_LINE))
    return fit(data, sigma_n, Hyper.of(sigma_f, l_r), np.zeros(0)).hyper


def fit(
    data: Dataset, sigma_n: float, hyper0: Hyper, line_phi0: np.ndarray, *, max_iter: int = MAX_ITER
) -> Fit:
    """Maximise L over (log σf, log l_r, φ of each line) from the given start; l_φ and σn stay fixed."""
    m = len(line_phi0)
    free = data.line != REFERENCE_LINE

    def negative(params: np.ndarray) -> tuple[float, np.ndarray]:
        hyper = Hyper(float(params[0]), float(params[1]), FIXED_LOG_L_PHI)
        ev = log_marginal_likelihood(hyper, sigma_n, data.with_phi(tap_phi(data.line, params[2:])))
        grad_phi = np.bincount(data.line[free], weights=ev.grad_x[free, 1], minlength=m)
        return -ev.value, -np.concatenate([ev.grad_hyper[:2], grad_phi])

    start = np.concatenate([[hyper0.log_sigma_f, hyper0.log_l_r], np.clip(line_phi0, -PHI_BOUND, PHI_BOUND)])
    bounds = [LOG_SIGMA_F_BOUNDS, LOG_L_R_BOUNDS] + [(-PHI_BOUND, PHI_BOUND)] * m
    start[:2] = np.clip(start[:2], [b[0] for b in bounds[:2]], [b[1] for b in bounds[:2]])
    res = optimize.minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds,
                            options={"maxiter": max_iter, "ftol": FTOL})
    hyper = Hyper(float(res.x[0]), float(res.x[1]), FIXED_LOG_L_PHI)
    return Fit(hyper, np.array(res.x[2:], dtype=np.float64), -float(res.fun), int(res.nfev))
