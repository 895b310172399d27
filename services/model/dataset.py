"""The one checked dataset type the maths takes: inputs X = (r, φ) per tap, outputs Y (n × D), line ids.

D is the taxel count of the model's reference tap: 2 × pins (dx, dy of each pin; 254 for the 127-pin
TacTip). Nothing here fixes it; ``check_width`` holds every later tap to the reference's count.

Public entry points (OnlineModel, the server) check raw arrays with ``check_taxels`` / ``check_line``
and build a ``Dataset``; the objective, fitting and prediction trust it. ``S = YYᵀ`` is precomputed once
when n < D, since the likelihood then only needs n×n matrices.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from edgetrace.shared.errors import MessageError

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
    """``values`` as finite float64 of shape (D,), or (k, D) with ``rows``, D even and ≥ 2 (dx, dy of
    each pin); else a MessageError naming ``name``."""
    arr = np.asarray(values, dtype=np.float64) if _numeric(values) else None
    want = "k×D" if rows else "D"
    if arr is None or arr.ndim != (2 if rows else 1):
        got = "non-numeric values" if arr is None else f"shape {list(arr.shape)}"
        raise MessageError(f"{name} must be numeric with shape {want} (D = 2 × pins); got {got} instead",
                           field=name)
    width = arr.shape[-1]
    if width < 2 or width % 2:
        raise MessageError(f"{name} must have an even number of values per tap (dx, dy of each pin), "
                           f"at least 2; got {width} instead", field=name)
    _check_finite(arr, name)
    return arr


def check_width(taxels: np.ndarray, width: int, name: str = "taxels") -> np.ndarray:
    """``taxels`` (D or k×D) if D is the model's taxel count ``width`` (its reference tap's); else a
    MessageError naming both counts."""
    got = taxels.shape[-1]
    if got != width:
        raise MessageError(
            f"{name} must have {width} values per tap ({width // 2} pins × dx, dy, as this model's reference "
            f"tap); got {got} ({got // 2} pins) instead", field=name)
    return taxels


def check_line(
    taxels: object, positions_mm: object, name: str = "positions_mm"
) -> tuple[np.ndarray, np.ndarray]:
    """A line of taps (k×D) with strictly increasing positions (k mm), k ≥ MIN_LINE_TAPS; ``name`` is
    what the positions are called in errors (e.g. r_mm for known labels)."""
    y = check_taxels(taxels, "taxels", rows=True)
    p = np.asarray(positions_mm, dtype=np.float64) if _numeric(positions_mm) else None
    if p is None or p.ndim != 1:
        raise MessageError(f"{name} must be a 1-D numeric array", field=name)
    if y.shape[0] < MIN_LINE_TAPS:
        raise MessageError(
            f"a line must have at least {MIN_LINE_TAPS} taps to bracket an edge; got {y.shape[0]} instead",
            field="taxels",
        )
    if p.shape[0] != y.shape[0]:
        raise MessageError(
            f"{name} must have one value per tap ({y.shape[0]}); got {p.shape[0]} instead", field=name)
    _check_finite(p, name)
    steps = np.diff(p)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise MessageError(
            f"{name} must be strictly increasing; got {p[i]} then {p[i + 1]} at index {i + 1}", field=name)
    return y, p


def check_distance(value: float | None, name: str) -> float | None:
    """``value`` if it is None or a finite distance ≥ 0 (mm); else a MessageError naming ``name``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
            math.isfinite(value) and value >= 0):
        raise MessageError(f"{name} must be a finite distance ≥ 0 mm; got {value!r} instead", field=name)
    return float(value)


def check_position(value: object, name: str) -> float | None:
    """``value`` if it is None or a finite position (mm); else a MessageError naming ``name``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise MessageError(f"{name} must be a finite position in mm; got {value!r} instead", field=name)
    return float(value)


def _numeric(values: object) -> bool:
    try:
        return np.asarray(values).dtype.kind in "fiu"
    except (TypeError, ValueError):
        return False


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise MessageError(f"{name} must be finite; got {arr[tuple(bad)]} at index {bad}", field=name)
