"""Pin tracking: a neutral frame's pins in a canonical order, then a gated one-to-one assignment per frame.

The pin count is the sensor's, read from the neutral frame: any centred hexagonal number (1 + 3k(k+1):
127 on the paper's 6-ring tip, 331 on the 10-ring one). A few extra detections (glints on the dome's
rim, outside the pin array) are dropped; a neutral frame whose count is short of a whole layout by more
than that (pins missing) is refused.

Canonical order (stable when the neutral frame is recaptured): the centre pin first, then ring by ring
outwards, each ring in increasing image angle starting at the pin nearest the lattice direction
(the mean direction of the centre's six neighbours, modulo 60°). Rings are hop counts in the pins'
Delaunay graph, which equal the hexagonal ring index of a TacTip's lattice however the dome distorts it;
a layout of concentric circles falls back to rings by radius. A recaptured neutral is matched to the
previous one, so the order survives even a layout this cannot read.
"""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import Delaunay, cKDTree

from edgetrace.services.pins.errors import TooFewPins

_FAR = 1e9
PREDICTION_ROUNDS = 3
WIDE_GATE = 1.5  # leftover pins may match leftover detections up to 0.75 pin spacings away (by default)


def hexagonal_counts(up_to: int) -> list[int]:
    """The centred hexagonal numbers 1, 7, 19, 37, 61, 91, 127, … not above ``up_to``."""
    out, k = [], 0
    while 1 + 3 * k * (k + 1) <= up_to:
        out.append(1 + 3 * k * (k + 1))
        k += 1
    return out


def ring_sizes(n: int) -> list[int]:
    """Pins per ring of a hex TacTip: 1, 6, 12, … summing to ``n`` (127 → six rings)."""
    sizes, total, k = [1], 1, 1
    while total < n:
        sizes.append(6 * k)
        total += 6 * k
        k += 1
    if total != n:
        raise ValueError(f"{n} pins is not a centred hexagonal number (1, 7, 19, 37, 61, 91, 127, …)")
    return sizes


def pin_spacing(points: np.ndarray) -> float:
    """Median distance from each pin to its nearest neighbour (px)."""
    dist, _ = cKDTree(points).query(points, k=2)
    return float(np.median(dist[:, 1]))


def canonical_order(points: np.ndarray) -> np.ndarray:
    """Indices that put ``points`` (P×2) in the canonical order described in the module docstring."""
    sizes = ring_sizes(len(points))
    centre = int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    rings = _graph_rings(points, centre)
    if [int(np.sum(rings == k)) for k in range(len(sizes))] != sizes:
        rings = _radius_rings(points, centre, sizes)
    origin = points[centre]
    angles = np.arctan2(points[:, 1] - origin[1], points[:, 0] - origin[0])
    ref = _lattice_direction(angles[rings == 1])
    rel = np.mod(angles - ref + np.pi, 2 * np.pi) - np.pi
    order = [centre]
    for k in range(1, len(sizes)):
        members = np.flatnonzero(rings == k)
        start = members[np.argmin(np.abs(rel[members]))]
        ccw = np.mod(rel[members] - rel[start], 2 * np.pi)
        order.extend(members[np.argsort(ccw, kind="stable")].tolist())
    return np.asarray(order)


def _graph_rings(points: np.ndarray, centre: int) -> np.ndarray:
    """Hop count of every pin from ``centre`` over Delaunay edges no longer than 1.6 pin spacings."""
    limit = 1.6 * pin_spacing(points)
    neighbours: list[set[int]] = [set() for _ in points]
    for tri in Delaunay(points).simplices:
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            if np.linalg.norm(points[a] - points[b]) <= limit:
                neighbours[a].add(int(b))
                neighbours[b].add(int(a))
    hops = np.full(len(points), -1)
    hops[centre] = 0
    queue = deque([centre])
    while queue:
        i = queue.popleft()
        for j in neighbours[i]:
            if hops[j] < 0:
                hops[j] = hops[i] + 1
                queue.append(j)
    return hops


def _radius_rings(points: np.ndarray, centre: int, sizes: list[int]) -> np.ndarray:
    """Rings of a concentric-circle layout: the pins sorted by distance from the centre, cut by ring size."""
    dist = np.linalg.norm(points - points[centre], axis=1)
    rings = np.empty(len(points), dtype=int)
    bounds = np.cumsum([0, *sizes])
    for k, (lo, hi) in enumerate(itertools.pairwise(bounds)):
        rings[np.argsort(dist, kind="stable")[lo:hi]] = k
    return rings


def _lattice_direction(angles: np.ndarray) -> float:
    """The mean of six neighbour directions modulo 60°, in [−15°, 45°): a 6-fold lattice must be cut
    somewhere, and this puts the ambiguous cut halfway between the two usual layouts (a row of pins
    along x, 0°, or along y, 30°)."""
    mean = float(np.angle(np.mean(np.exp(6j * angles))) / 6.0)
    return float(np.mod(mean + np.pi / 12, np.pi / 3) - np.pi / 12)


def assign(reference: np.ndarray, points: np.ndarray, gate_px: float) -> np.ndarray:
    """For each reference pin, the index of its one-to-one match in ``points`` within ``gate_px``, or −1."""
    match = np.full(len(reference), -1)
    if len(points) == 0:
        return match
    ref = np.where(np.isfinite(reference), reference, _FAR)
    cost = np.linalg.norm(ref[:, None, :] - points[None, :, :], axis=2)
    cost[cost > gate_px] = _FAR
    rows, cols = linear_sum_assignment(cost)
    ok = cost[rows, cols] <= gate_px
    match[rows[ok]] = cols[ok]
    return match


def neutral_pins(points: np.ndarray, expected: int = 0) -> np.ndarray:
    """The pins of a neutral frame's detections: all of them when they make a whole hexagonal layout, else
    the largest whole layout nearest the pattern's median centre when the rest are a few strays (glints on
    the rim: fewer than half the next ring). Raises TooFewPins when pins look missing, or when the layout
    is not of ``expected`` pins (0 = any)."""
    found = _whole_layout(points)
    if expected and len(found) != expected:
        raise TooFewPins(f"the neutral frame shows a {len(found)}-pin layout ({len(points)} detections) but "
                         f"{expected} pins are expected (EDGETRACE_PINS_PINS)", field="neutral")
    return found


def _whole_layout(points: np.ndarray) -> np.ndarray:
    """See ``neutral_pins``."""
    counts = hexagonal_counts(len(points))
    if len(points) < 7:
        raise TooFewPins(f"the neutral frame must show a whole pin layout (7, 19, 37, … 127, … pins); found "
                         f"{len(points)}", field="neutral")
    n = counts[-1]
    extra = len(points) - n
    if extra == 0:
        return points
    next_ring = 6 * len(counts)
    if extra >= next_ring / 2:
        raise TooFewPins(
            f"the neutral frame shows {len(points)} pins: {n} make a whole {len(counts) - 1}-ring layout and "
            f"{extra} more do not — is a {n + next_ring}-pin tip missing {n + next_ring - len(points)} pins?",
            field="neutral")
    dist = np.linalg.norm(points - np.median(points, axis=0), axis=1)
    return points[np.sort(np.argsort(dist, kind="stable")[:n])]


class PinTracker:
    """Pins locked to a neutral frame's canonical order; ``sequence()`` follows them frame by frame. The
    pin count is the neutral's (``expected`` > 0 insists on one).

    Each frame is matched one-to-one to the pins' last known positions (gated by ``gate_px``, default half
    the neutral pin spacing); a pin with no match within the gate is NaN for that frame, never guessed.
    """

    def __init__(self, neutral_points: np.ndarray, *, gate_px: float = 0.0,
                 previous: np.ndarray | None = None, expected: int = 0) -> None:
        points = neutral_pins(np.asarray(neutral_points, dtype=np.float64).reshape(-1, 2), expected)
        self.spacing = pin_spacing(points)
        self.gate_px = gate_px if gate_px > 0 else 0.5 * self.spacing
        self.neutral = self._ordered(points, previous)
        near = cKDTree(self.neutral).query_pairs(1.6 * self.spacing, output_type="ndarray")
        self.neighbours = np.eye(len(points))
        self.neighbours[near[:, 0], near[:, 1]] = self.neighbours[near[:, 1], near[:, 0]] = 1.0

    def _ordered(self, points: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
        """Canonical order, or the previous neutral's order when every pin matches it within the gate."""
        if previous is not None and len(previous) == len(points):
            match = assign(previous, points, self.gate_px)
            if np.all(match >= 0):
                return points[match]
        return points[canonical_order(points)]

    def sequence(self) -> PinSequence:
        """A new sequence of frames (one tap) starting from the neutral positions."""
        return PinSequence(self.neutral.copy(), self.gate_px, self.neighbours)


class PinSequence:
    """One run of frames: each frame matched to where every pin was last seen in this run.

    When some pins find no match within the gate (a fast press moves them further than the gate between
    frames), the frame is matched again, keeping whichever matching finds more pins: to where each pin's
    last step would take it (the press is steady), then, up to PREDICTION_ROUNDS times, to each pin's
    last position moved by the mean step of itself and its neutral neighbours that did match (the skin
    is continuous, so neighbours move together; each round reaches a ring of neighbours further). Pins
    still unmatched then take leftover detections near their predicted place (``_leftovers``)."""

    def __init__(self, start: np.ndarray, gate_px: float, neighbours: np.ndarray | None = None) -> None:
        self._last = start
        self._step = np.zeros_like(start)
        self._gate_px = gate_px
        self._neighbours = np.eye(len(start)) if neighbours is None else neighbours

    def update(self, points: np.ndarray) -> np.ndarray:
        """This frame's pins (P×2, canonical order; NaN rows where a pin was not found)."""
        match = assign(self._last, points, self._gate_px)
        if not np.all(match >= 0) and len(points):
            match = self._recover(points, match)
        found = match >= 0
        out = np.full_like(self._last, np.nan)
        out[found] = points[match[found]]
        self._step[found] = out[found] - self._last[found]
        self._last[found] = out[found]
        return out

    def _recover(self, points: np.ndarray, match: np.ndarray) -> np.ndarray:
        """A better matching than ``match`` from the predictions described in the class docstring."""
        best = match
        steady = assign(self._last + self._step, points, self._gate_px)
        if np.count_nonzero(steady >= 0) > np.count_nonzero(best >= 0):
            best = steady
        for _ in range(PREDICTION_ROUNDS):
            if np.all(best >= 0) or not np.any(best >= 0):
                break
            again = assign(self._predicted(points, best), points, self._gate_px)
            if np.count_nonzero(again >= 0) <= np.count_nonzero(best >= 0):
                break
            best = again
        if not np.any(best >= 0):
            return best
        return self._leftovers(self._predicted(points, best), points, best)

    def _leftovers(self, predicted: np.ndarray, points: np.ndarray, match: np.ndarray) -> np.ndarray:
        """``match`` with the pins still unmatched matched, within WIDE_GATE × the gate of their predicted
        place, to the detections no pin took: a noisy sensor's pins jitter further than the gate between
        two frames, and a detection left over next to a pin left over is that pin."""
        lost = np.flatnonzero(match < 0)
        free = np.setdiff1d(np.arange(len(points)), match[match >= 0])
        if len(lost) == 0 or len(free) == 0:
            return match
        extra = assign(predicted[lost], points[free], WIDE_GATE * self._gate_px)
        out = match.copy()
        out[lost[extra >= 0]] = free[extra[extra >= 0]]
        return out

    def _predicted(self, points: np.ndarray, match: np.ndarray) -> np.ndarray:
        """Last positions moved by the mean step of each pin's matched neighbourhood (itself included)."""
        found = match >= 0
        step = np.zeros_like(self._last)
        step[found] = points[match[found]] - self._last[found]
        weight = self._neighbours @ found.astype(np.float64)
        mean = (self._neighbours @ step) / np.maximum(weight, 1.0)[:, None]
        return self._last + mean
