"""The squared-exponential kernel of the paper (eq. 2) over inputs x = (r, φ), with log parameters.

k(x, x') = σf² exp(−½ ((r − r')²/l_r² + (φ − φ')²/l_φ²)). Parameters are held as logs so every value
an optimiser proposes is a valid (positive) kernel; ``Hyper`` checks itself on construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Hyper:
    """Kernel hyperparameters θ = (σf, l_r, l_φ), stored as natural logs."""

    log_sigma_f: float
    log_l_r: float
    log_l_phi: float = 0.0

    def __post_init__(self) -> None:
        for name in ("log_sigma_f", "log_l_r", "log_l_phi"):
            value = getattr(self, name)
            if not math.isfinite(value) or abs(value) > 50:
                raise ValueError(f"{name} must be finite and within ±50; got {value} instead")

    @classmethod
    def of(cls, sigma_f: float, l_r: float, l_phi: float = 1.0) -> Hyper:
        """θ from positive values (σf in taxel units, l_r in mm, l_φ in φ units)."""
        if min(sigma_f, l_r, l_phi) <= 0:
            raise ValueError(f"σf, l_r, l_φ must be positive; got {sigma_f}, {l_r}, {l_phi} instead")
        return cls(math.log(sigma_f), math.log(l_r), math.log(l_phi))

    @property
    def sigma_f(self) -> float:
        return math.exp(self.log_sigma_f)

    @property
    def l_r(self) -> float:
        return math.exp(self.log_l_r)

    @property
    def l_phi(self) -> float:
        return math.exp(self.log_l_phi)


def scaled_sq_dists(hyper: Hyper, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Δr²/l_r², Δφ²/l_φ²) between every row of ``a`` (n×2) and of ``b`` (m×2), each n×m."""
    dr = np.subtract.outer(a[:, 0], b[:, 0]) / hyper.l_r
    dphi = np.subtract.outer(a[:, 1], b[:, 1]) / hyper.l_phi
    return dr * dr, dphi * dphi


def cross(hyper: Hyper, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """K_f(a, b): the noise-free covariance between inputs ``a`` (n×2) and ``b`` (m×2)."""
    r2, phi2 = scaled_sq_dists(hyper, a, b)
    return hyper.sigma_f**2 * np.exp(-0.5 * (r2 + phi2))


def cross_vector(hyper: Hyper, x: np.ndarray, point: np.ndarray) -> np.ndarray:
    """k(x_i, point) for every row of ``x`` (n×2) and one input ``point`` (2,): the n-vector k*."""
    dr = (x[:, 0] - point[0]) / hyper.l_r
    dphi = (x[:, 1] - point[1]) / hyper.l_phi
    return hyper.sigma_f**2 * np.exp(-0.5 * (dr * dr + dphi * dphi))
