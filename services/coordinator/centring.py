"""Where a line of taps across a straight edge is centred on it, from the pins' movement alone.

A tap's pin energy ‖taxels‖² is the noise's share (the same at every tap) plus the share of the pins the
object presses, which grows with how much of the dome's contact lies on the object. A dome centred on a
straight edge has half its contact on the object, so the edge is where the energy is half-way between free
space and pressing. Unlike the least-dissimilar tap, this does not depend on what the reference tap looked
like: it is the physical definition of "centred" used to move a start off a corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """Each tap's pin energy from free space (0, the ``free`` level) to pressing (1): the ``pressing`` level
    or the line's own inner quarter, whichever moved the pins more (the line runs from the object out)."""
    energy = np.asarray(norms, dtype=float) ** 2
    k = max(1, len(energy) // 4)
    full = max(pressing**2, float(energy[:k].mean()))
    return (energy - free**2) / max(full - free**2, 1e-12)


def centre_by_energy(positions_mm: np.ndarray, norms: np.ndarray, free: float, pressing: float, *,
                     smooth: int = 3) -> Centring:
    """The position along the line (positions increasing outward) where its energy coverage, smoothed over
    ``smooth`` (odd) neighbouring taps, first falls through ½ coming in from the free end."""
    p = np.asarray(positions_mm, dtype=float)
    c = energy_coverage(norms, free, pressing)
    k = max(1, len(c) // 4)
    if float(c[-k:].mean()) > FREE_END:
        return Centring(None, +1)
    if float(c[:k].mean()) < PRESSING_END:
        return Centring(None, -1)
    pad = smooth // 2
    c = np.convolve(np.pad(c, pad, mode="edge"), np.ones(smooth) / smooth, mode="valid")
    for i in range(len(c) - 1, 0, -1):
        if c[i - 1] >= 0.5 > c[i]:
            return Centring(float(p[i] + (0.5 - c[i]) / (c[i - 1] - c[i]) * (p[i - 1] - p[i])))
    return Centring(None)
