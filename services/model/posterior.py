"""The GP posterior given (θ, σn, inputs X, outputs Y): the one factorisation prediction and labelling share.

Built once per (θ, σn, X, Y): K = K_f(X, X) + σn² I, its lower Cholesky factor L (with jitter if K is
singular, see objective.cholesky), α = K⁻¹Y by two triangular solves, and K⁻¹ from L (LAPACK potri).
Prediction (predict.Predictor), the φ search of a new line (labelling.Conditional) and the 1-D
dissimilarity profile (dissimilarity.ProfileGP) all read it; none refactors K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from edgetrace.services.model.kernel import Hyper, cross
from edgetrace.services.model.objective import NumericalError, cholesky, covariance, inverse_from_cholesky


@dataclass(frozen=True)
class Posterior:
    """A GP conditioned on ``x`` (n×2: r, φ) and ``y`` (n×D, or n): L, α and K⁻¹; immutable."""

    hyper: Hyper
    sigma_n: float
    x: np.ndarray
    chol: np.ndarray
    alpha: np.ndarray
    k_inv: np.ndarray
    jitter: float

    @classmethod
    def of(cls, hyper: Hyper, sigma_n: float, x: np.ndarray, y: np.ndarray) -> Posterior:
        """Factorise K of inputs ``x`` and solve for ``y``; NumericalError (with the kernel named) if K
        stays singular after every jitter retry."""
        try:
            chol, jitter = cholesky(covariance(hyper, sigma_n, x))
        except NumericalError as exc:
            raise NumericalError(
                f"the GP posterior of {x.shape[0]} inputs could not be factorised with "
                f"σf {hyper.sigma_f:.4g}, l_r {hyper.l_r:.4g} mm, l_φ {hyper.l_phi:.4g}, σn {sigma_n:.4g}: "
                f"{exc}") from exc
        alpha = linalg.cho_solve((chol, True), y, check_finite=False)
        return cls(hyper, sigma_n, x, chol, alpha, inverse_from_cholesky(chol), jitter)

    def mean(self, points: np.ndarray) -> np.ndarray:
        """The posterior mean K_f(points, X) α at inputs ``points`` (m×2)."""
        return cross(self.hyper, points, self.x) @ self.alpha

    def whitened(self, k_cross: np.ndarray) -> np.ndarray:
        """V = L⁻¹ K_f(X, points) from K_f(points, X) (m×n); Σ V² down each column is k*ᵀK⁻¹k*."""
        return linalg.solve_triangular(self.chol, k_cross.T, lower=True, check_finite=False)
