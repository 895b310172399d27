"""Where a line of taps across a straight edge is centred on it, from the pins' movement alone.

A tap's pin energy ‖taxels‖² is the noise's share (the same at every tap) plus the share of the pins the
object presses, which grows with how much of the dome's contact lies on the object. A dome centred on a
straight edge has half its contact on the object, so the edge is where the energy is half-way between free
space and pressing. That half-point is off the true edge by a bias that depends on the sensor (its contact
size and mechanics), so it is used only through differences: lines taken alike beside a corner share the
bias, and where they cross the edge gives the edge's direction (``edge_beside_corner``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

FREE_END = 0.25
"""A line reaches free space if its outer quarter covers less than this."""
PRESSING_END = 0.5
"""A line presses the object enough to cross the edge if its inner quarter covers more than this."""


@dataclass(frozen=True)
class Centring:
    """Where the line is centred (mm along it), or which way to move it to cross the edge: +1 outward (it
    never reached free space), −1 inward (it never pressed the object)."""

    centre_mm: float | None
    shift: int = 0


def energy_coverage(norms: np.ndarray, free: float, pressing: float) -> np.ndarray:
    """Each tap's pin energy from free space (0, the ``free`` level) to pressing (1, the ``pressing``
    level): fixed levels, so that lines taken alike are read alike."""
    energy = np.asarray(norms, dtype=float) ** 2
    return (energy - free**2) / max(pressing**2 - free**2, 1e-12)


def end_means(values: np.ndarray) -> tuple[float, float]:
    """The mean of a line's first quarter and of its last (at least one value each): its two ends."""
    v = np.asarray(values, dtype=float)
    k = max(1, len(v) // 4)
    return float(v[:k].mean()), float(v[-k:].mean())


def centre_by_energy(positions_mm: np.ndarray, norms: np.ndarray, free: float, pressing: float) -> Centring:
    """The position along the line (positions increasing outward) where a logistic step from pressing (1)
    to free space (0), fitted to the line's energy coverage by least squares (centre and width), is at ½:
    every tap of the transition counts, not only the two around the crossing."""
    p = np.asarray(positions_mm, dtype=float)
    c = energy_coverage(norms, free, pressing)
    inner, outer = end_means(c)
    if outer > FREE_END:
        return Centring(None, +1)
    if inner < PRESSING_END:
        return Centring(None, -1)
    fitted = _fit_step(p, c)
    return Centring(None if fitted is None else fitted[0])


def level_crossing(positions_mm: np.ndarray, norms: np.ndarray, free: float, pressing: float,
                   level: float) -> float | None:
    """Where a line's energy coverage (positions increasing outward) falls through ``level``, on the
    logistic step fitted to it; None unless its inner quarter covers more than ``level`` and its outer
    quarter less (a line at a grazing angle to a rounded edge can cross it while every tap still touches)."""
    order = np.argsort(positions_mm)
    p = np.asarray(positions_mm, dtype=float)[order]
    c = energy_coverage(np.asarray(norms)[order], free, pressing)
    inner, outer = end_means(c)
    if not (0.0 < level < 1.0 and inner > level > outer):
        return None
    fitted = _fit_step(p, c)
    if fitted is None:
        return None
    centre, width = fitted
    at = centre + width * float(np.log(1.0 / level - 1.0))
    return float(at) if p[0] <= at <= p[-1] else None


def _fit_step(p: np.ndarray, c: np.ndarray) -> tuple[float, float] | None:
    """The logistic step (centre, width) fitted by least squares to coverage ``c`` at positions ``p``."""
    start = float(p[int(np.argmin(np.abs(c - 0.5)))])
    span = float(p[-1] - p[0])
    try:
        (centre, width), _ = optimize.curve_fit(_step, p, np.clip(c, -0.5, 1.5), p0=[start, 2.0],
                                                bounds=([p[0], 0.1], [p[-1], span]))
    except (RuntimeError, ValueError):
        return None
    return float(centre), float(width)


def _step(x: np.ndarray, centre: float, width: float) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(np.clip((x - centre) / width, -50.0, 50.0)))


def edge_beside_corner(asides_mm: np.ndarray, crossings_mm: np.ndarray,
                       straight_mm: float) -> tuple[float, float] | None:
    """The edge leaving a corner, from lines parallel to the corner's normal at ``asides_mm`` along its
    tangent, crossing the edge ``crossings_mm`` along the normal: on a straight edge the crossing is linear
    in the aside, c = bias + slope · aside, and the edge itself passes through the corner (c = 0 at 0), so
    whatever the sensor's bias, the edge runs along (1, slope). Returns (slope, bias), or None if a
    crossing lies more than ``straight_mm`` across from the fitted edge (the edge is not straight there;
    measured across the edge, since a line meeting it at a grazing angle places it loosely along itself)."""
    slope, bias, across = crossing_line(asides_mm, crossings_mm)
    if len(across) > 2 and float(np.max(across)) > straight_mm:
        return None
    return slope, bias


def crossing_line(asides_mm: np.ndarray, crossings_mm: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The least-squares line c = bias + slope · aside through the crossings, and how far each crossing
    lies across the edge from it (slope, bias, distances)."""
    d, c = np.asarray(asides_mm, dtype=float), np.asarray(crossings_mm, dtype=float)
    slope, bias = np.polyfit(d, c, 1)
    return float(slope), float(bias), np.abs(c - (bias + slope * d)) / np.hypot(1.0, slope)
