"""The one checked dataset type the maths takes: inputs X = (r, φ) per tap, outputs Y (n × 254), line ids.

Public entry points (OnlineModel, the server) check raw arrays with ``check_taxels`` / ``check_line``
and build a ``Dataset``; the objective, fitting and prediction trust it. ``S = YYᵀ`` is precomputed once
when n < D, since the likelihood then only needs n×n matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.errors import MessageError
from shared.rig_messages import N_TAXELS

REFERENCE_LINE = -1
MIN_LINE_TAPS = 3


@dataclass(frozen=True)
class Dataset:
    """Taps of a model: ``x`` n×2 (r mm, φ), ``y`` n×D taxels, ``line`` n ints (REFERENCE_LINE: reference)."""

    x: np.ndarray
    y: np.ndarray
    line: np.ndarray
    s: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        n = self.y.shape[0]
        if self.x.shape != (n, 2) or self.line.shape != (n,) or self.y.ndim != 2 or n == 0:
            raise ValueError(
                f"dataset must have x n×2, y n×D, line n with n ≥ 1; got {self.x.shape}, {self.y.shape}, "
                f"{self.line.shape} instead"
            )
        if not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y))):
            raise ValueError("dataset x and y must be finite")
        if self.s is None and n < self.y.shape[1]:
            object.__setattr__(self, "s", self.y @ self.y.T)

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    @property
    def d(self) -> int:
        return int(self.y.shape[1])

    def with_phi(self, phi: np.ndarray) -> Dataset:
        """The same taps with new φ values (one per tap); Y and S are shared, not copied."""
        x = np.column_stack([self.x[:, 0], phi])
        return Dataset(x, self.y, self.line, self.s)

    def appended(self, x: np.ndarray, y: np.ndarray, line: np.ndarray) -> Dataset:
        """These taps followed by new ones."""
        return Dataset(np.vstack([self.x, x]), np.vstack([self.y, y]), np.concatenate([self.line, line]))


def check_taxels(values: object, name: str = "taxels", *, rows: bool = False) -> np.ndarray:
    """``values`` as finite float64 of shape (254,), or (k, 254) with ``rows``; else a MessageError."""
    arr = np.asarray(values, dtype=np.float64) if _numeric(values) else None
    want = f"k×{N_TAXELS}" if rows else f"{N_TAXELS}"
    if arr is None or (arr.ndim, arr.shape[-1:]) != ((2 if rows else 1), (N_TAXELS,)):
        got = "non-numeric values" if arr is None else f"shape {list(arr.shape)}"
        raise MessageError(f"{name} must be numeric with shape {want}; got {got} instead", field=name)
    _check_finite(arr, name)
    return arr


def check_line(taxels: object, positions_mm: object) -> tuple[np.ndarray, np.ndarray]:
    """A line of taps (k×254) with strictly increasing positions (k mm), k ≥ MIN_LINE_TAPS."""
    y = check_taxels(taxels, "taxels", rows=True)
    p = np.asarray(positions_mm, dtype=np.float64) if _numeric(positions_mm) else None
    if p is None or p.ndim != 1:
        raise MessageError("positions_mm must be a 1-D numeric array", field="positions_mm")
    if y.shape[0] < MIN_LINE_TAPS:
        raise MessageError(
            f"a line must have at least {MIN_LINE_TAPS} taps to bracket an edge; got {y.shape[0]} instead",
            field="taxels",
        )
    if p.shape[0] != y.shape[0]:
        raise MessageError(
            f"positions_mm must have one value per tap ({y.shape[0]}); got {p.shape[0]} instead",
            field="positions_mm",
        )
    _check_finite(p, "positions_mm")
    steps = np.diff(p)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise MessageError(
            f"positions_mm must be strictly increasing; got {p[i]} then {p[i + 1]} at index {i + 1}",
            field="positions_mm",
        )
    return y, p


def _numeric(values: object) -> bool:
    try:
        return np.asarray(values).dtype.kind in "fiu"
    except (TypeError, ValueError):
        return False


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise MessageError(f"{name} must be finite; got {arr[tuple(bad)]} at index {bad}", field=name)
