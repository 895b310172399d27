"""The GP-LVM objective: the log marginal likelihood of the paper's eq. 1 and its analytic gradients.

    L = −(D/2) log|K| − ½ tr(K⁻¹ Y Yᵀ) − (D n/2) log 2π,   K = K_f(X, X) + σn² I

(the authors' code scaled log|K| by n instead of D; this is the correct form). With α = K⁻¹Y and
W = ∂L/∂K = ½(ααᵀ − D K⁻¹) every gradient is a weighted sum over W∘K_f. One Cholesky per evaluation;
if it fails, jitter (1e-6 · mean diagonal, ×10 per retry) is added to the diagonal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from edgetrace.services.model.dataset import Dataset
from edgetrace.services.model.kernel import Hyper, cross, scaled_sq_dists
from edgetrace.shared.errors import EdgetraceError

_JITTER_TRIES = 6


class NumericalError(EdgetraceError):
    """The covariance stayed singular after every jitter retry."""

    code = "numerical"


@dataclass(frozen=True)
class Evaluation:
    """L and its gradients: θ as (∂/∂log σf, ∂/∂log l_r, ∂/∂log l_φ), σn, and every input (n×2: r, φ)."""

    value: float
    grad_hyper: np.ndarray
    grad_log_sigma_n: float
    grad_x: np.ndarray


def cholesky(k: np.ndarray) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of ``k`` and the jitter it needed (0.0 when none)."""
    jitter = 0.0
    for _ in range(_JITTER_TRIES):
        try:
            kj = k if jitter == 0.0 else k + jitter * np.eye(k.shape[0])
            return linalg.cholesky(kj, lower=True, check_finite=False), jitter
        except linalg.LinAlgError:
            jitter = 1e-6 * float(np.mean(np.diag(k))) if jitter == 0.0 else jitter * 10.0
    raise NumericalError(
        f"covariance is not positive definite even with jitter {jitter:.3g}; "
        "σn may be too small for these taps, or taps are duplicated"
    )


def inverse_from_cholesky(chol: np.ndarray) -> np.ndarray:
    """K⁻¹ from its lower Cholesky factor (LAPACK potri, a third of the cost of solving against I).

    potri writes the lower triangle only; the rest is the factor's, which scipy's cholesky leaves zero,
    so K⁻¹ = low + lowᵀ − diag(low) (exact: the diagonal is 2d − d)."""
    inv, info = linalg.lapack.dpotri(chol, lower=True)
    if info != 0:
        raise NumericalError(f"inverting the covariance failed (LAPACK potri info={info})")
    full = inv + inv.T
    full[np.diag_indices_from(full)] -= np.diag(inv)
    return full


def covariance(hyper: Hyper, sigma_n: float, x: np.ndarray) -> np.ndarray:
    """K = K_f(x, x) + σn² I."""
    return _with_noise(cross(hyper, x, x), sigma_n)


def _with_noise(kf: np.ndarray, sigma_n: float) -> np.ndarray:
    """K_f + σn² I (a new array; ``kf`` is left as it is)."""
    k = kf.copy()
    k[np.diag_indices_from(k)] += sigma_n**2
    return k


def _factorised(
    hyper: Hyper, sigma_n: float, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the likelihood and the information both start from: K_f, the scaled squared distances
    (Δr²/l_r², Δφ²/l_φ²), the Cholesky factor of K = K_f + σn² I, and K⁻¹."""
    r2, phi2 = scaled_sq_dists(hyper, x, x)
    kf = hyper.sigma_f**2 * np.exp(-0.5 * (r2 + phi2))
    chol, _ = cholesky(_with_noise(kf, sigma_n))
    return kf, r2, phi2, chol, inverse_from_cholesky(chol)


def log_marginal_likelihood(hyper: Hyper, sigma_n: float, data: Dataset) -> Evaluation:
    """L(θ, σn, X; Y) of eq. 1 with every analytic gradient."""
    kf, r2, phi2, chol, k_inv = _factorised(hyper, sigma_n, data.x)
    n, d = data.n, data.d
    if data.s is not None:
        m = k_inv @ data.s
        quad = float(np.trace(m))
        aat = m @ k_inv
    else:
        alpha = k_inv @ data.y
        quad = float(np.sum(data.y * alpha))
        aat = alpha @ alpha.T
    logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
    value = -0.5 * d * logdet - 0.5 * quad - 0.5 * d * n * math.log(2.0 * math.pi)
    aat = 0.5 * (aat + aat.T)  # symmetric in exact arithmetic; rounding is not
    w = 0.5 * (aat - d * k_inv)
    return Evaluation(value, *_gradients(hyper, sigma_n, data.x, w, kf, r2, phi2))


def _gradients(
    hyper: Hyper, sigma_n: float, x: np.ndarray, w: np.ndarray, kf: np.ndarray,
    r2: np.ndarray, phi2: np.ndarray,
) -> tuple[np.ndarray, float, np.ndarray]:
    """Chain rule from W = ∂L/∂K to θ, σn and the inputs (r2, phi2: the scaled squared distances)."""
    wk = w * kf
    grad_hyper = np.array([2.0 * wk.sum(), float(np.sum(wk * r2)), float(np.sum(wk * phi2))])
    grad_sn = 2.0 * sigma_n**2 * float(np.trace(w))
    row = wk.sum(axis=1)
    scales = np.array([hyper.l_r, hyper.l_phi]) ** 2
    grad_x = -2.0 * (x * row[:, None] - wk @ x) / scales
    return grad_hyper, grad_sn, grad_x


def fisher_information(hyper: Hyper, sigma_n: float, data: Dataset, groups: np.ndarray, m: int) -> np.ndarray:
    """Expected information of L in (log σf, log l_r, ψ_0..ψ_{m−1}): F_pq = (D/2) tr(K⁻¹ ∂_pK K⁻¹ ∂_qK).

    ψ_g is the φ shared by the taps with ``groups == g`` (other taps, e.g. the reference, are fixed).
    With M = K⁻¹ and E = ∂k(x_i, x_j)/∂φ_i (antisymmetric), ∂K/∂ψ_g = P_g E − E P_g (P_g selects the
    group's rows), which gives F_ψψ' = D Σ_{i∈g, j∈g'} [(EM)_ij (EM)_ji + M_ij (EMEᵀ)_ij] and
    F_ψθ = D Σ_{i∈g} Σ_j E_ij (M ∂_θK M)_ij; and M K_f M = M − σn² M² for θ = log σf. Five n³ products.
    """
    kf, r2, _, _, inv = _factorised(hyper, sigma_n, data.x)
    d_sigma = 2.0 * (inv - sigma_n**2 * (inv @ inv))           # M (∂K/∂log σf) M
    d_len = inv @ ((kf * r2) @ inv)                              # M (∂K/∂log l_r) M
    e = -kf * np.subtract.outer(data.x[:, 1], data.x[:, 1]) / hyper.l_phi**2
    em = e @ inv
    member = np.zeros((data.n, m))
    on = groups >= 0
    member[np.flatnonzero(on), groups[on]] = 1.0
    d = data.d
    out = np.empty((m + 2, m + 2))
    out[0, 0] = d * float(np.sum(d_sigma * kf))                 # (D/2) tr(M ∂σ M ∂σ), ∂σ = 2K_f
    out[0, 1] = out[1, 0] = 0.5 * d * float(np.sum(d_sigma * kf * r2))
    out[1, 1] = 0.5 * d * float(np.sum(d_len * kf * r2))
    out[2:, 0] = out[0, 2:] = d * (member.T @ np.sum(e * d_sigma, axis=1))
    out[2:, 1] = out[1, 2:] = d * (member.T @ np.sum(e * d_len, axis=1))
    both = em * em.T + inv * (em @ e.T)
    out[2:, 2:] = d * (member.T @ both @ member)
    return out
