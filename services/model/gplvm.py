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
from scipy import linalg, optimize

from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.kernel import Hyper
from edgetrace.services.model.objective import NumericalError, fisher_information, log_marginal_likelihood

FIXED_LOG_L_PHI = 0.0
PHI_BOUND = 10.0
LOG_SIGMA_F_BOUNDS = (math.log(1e-3), math.log(1e4))
LOG_L_R_BOUNDS = (math.log(0.2), math.log(200.0))
MAX_ITER = 60
# stop when L changes by < 1e-8 relative: far below any difference that matters (L ~ 1e4-1e6 nats)
FTOL = 1e-8
# the warm refit: quasi-Newton steps from the Fisher information until the predicted gain < GAIN_TOL nats
SCORING_STEPS = 12
GAIN_TOL = 1e-3
BACKTRACKS = 4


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
    objective = FitObjective(data, sigma_n, len(line_phi0))
    start = objective.start(hyper0, line_phi0)
    res = optimize.minimize(objective.negative, start, jac=True, method="L-BFGS-B", bounds=objective.bounds,
                            options={"maxiter": max_iter, "ftol": FTOL})
    return objective.result(np.asarray(res.x), -float(res.fun), int(res.nfev))


def refit(data: Dataset, sigma_n: float, hyper0: Hyper, line_phi0: np.ndarray) -> Fit:
    """``fit`` from a warm start (the last revision's θ and φ, the new line's searched φ): quasi-Newton
    steps whose curvature starts as the Fisher information F instead of the identity.

    Near the optimum L is close to quadratic with curvature ≈ F (within a few per cent for θ; less for
    the φ of lines far from the rest), so the first step p += F⁻¹∇L already lands close, and BFGS
    updates of F (Powell-damped, kept positive definite) correct the rest: 3–6 likelihood evaluations
    where L-BFGS-B from the identity takes 10–35. Each step is backtracked until L increases. Stops when
    the predicted gain ½∇Lᵀ B⁻¹ ∇L < GAIN_TOL nats; if a step cannot increase L, or the steps run out,
    L-BFGS-B (``fit``) finishes from the best point reached.
    """
    objective = FitObjective(data, sigma_n, len(line_phi0))
    params = objective.start(hyper0, line_phi0)
    value, grad = objective.value_grad(params)
    evaluations, curvature = 1, objective.information(params)
    lower, upper = np.array(objective.bounds).T
    for _ in range(SCORING_STEPS if curvature is not None else 0):
        assert curvature is not None
        try:
            step = linalg.cho_solve(linalg.cho_factor(curvature), grad)
        except linalg.LinAlgError:
            break
        if 0.5 * float(grad @ step) < GAIN_TOL:
            return objective.result(params, value, evaluations)
        for t in 0.25 ** np.arange(BACKTRACKS):
            trial = np.clip(params + t * step, lower, upper)
            trial_value, trial_grad = objective.value_grad(trial)
            evaluations += 1
            if trial_value > value:
                break
        else:
            break
        curvature = _bfgs(curvature, trial - params, grad - trial_grad)
        params, value, grad = trial, trial_value, trial_grad
    done = fit(data, sigma_n, objective.hyper(params), params[2:])
    return Fit(done.hyper, done.line_phi, done.log_likelihood, evaluations + done.evaluations)


def _bfgs(b: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The BFGS update of a positive definite curvature ``b`` for step ``s`` and gradient change ``y``
    (of −L), Powell-damped so that it stays positive definite."""
    bs = b @ s
    sbs, ys = float(s @ bs), float(y @ s)
    if sbs <= 0:
        return b
    if ys < 0.2 * sbs:
        theta = 0.8 * sbs / (sbs - ys)
        y, ys = theta * y + (1 - theta) * bs, 0.2 * sbs
    return b - np.outer(bs, bs) / sbs + np.outer(y, y) / ys


class FitObjective:
    """L over the fitted parameters (log σf, log l_r, φ of each of ``m`` lines), with its bounds."""

    def __init__(self, data: Dataset, sigma_n: float, m: int) -> None:
        self.data, self.sigma_n, self.m = data, sigma_n, m
        self.free = data.line != REFERENCE_LINE
        self.bounds = [LOG_SIGMA_F_BOUNDS, LOG_L_R_BOUNDS] + [(-PHI_BOUND, PHI_BOUND)] * m

    def start(self, hyper0: Hyper, line_phi0: np.ndarray) -> np.ndarray:
        start = np.concatenate([[hyper0.log_sigma_f, hyper0.log_l_r], line_phi0])
        lower, upper = np.array(self.bounds).T
        return np.clip(start, lower, upper)

    @staticmethod
    def hyper(params: np.ndarray) -> Hyper:
        return Hyper(float(params[0]), float(params[1]), FIXED_LOG_L_PHI)

    def at(self, params: np.ndarray) -> Dataset:
        return self.data.with_phi(tap_phi(self.data.line, params[2:]))

    def value_grad(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        ev = log_marginal_likelihood(self.hyper(params), self.sigma_n, self.at(params))
        grad_phi = np.bincount(self.data.line[self.free], weights=ev.grad_x[self.free, 1], minlength=self.m)
        return ev.value, np.concatenate([ev.grad_hyper[:2], grad_phi])

    def information(self, params: np.ndarray) -> np.ndarray | None:
        """The Fisher information at ``params`` (a tiny ridge keeps it definite); None if K is singular."""
        try:
            info = fisher_information(self.hyper(params), self.sigma_n, self.at(params), self.data.line,
                                      self.m)
        except NumericalError:
            return None
        return info + 1e-9 * float(np.max(np.diag(info))) * np.eye(len(params))

    def negative(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = self.value_grad(params)
        return -value, -grad

    def result(self, params: np.ndarray, value: float, evaluations: int) -> Fit:
        return Fit(self.hyper(params), np.array(params[2:], dtype=np.float64), value, evaluations)
