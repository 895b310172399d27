"""Pin tracking: a neutral frame's pins in a canonical order, then a gated one-to-one assignment per frame
to predictions anchored on the neutral lattice (PinSequence).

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
GATE_SHARE = 0.7  # a detection may be a pin's up to 0.7 of the pin's local spacing from where it is predicted
SETTLE_ROUNDS = 3
REFINE_ROUNDS = 2
CLEAR_SHARE = 0.5  # a frame whose pins all lie this share of their gates from prediction is clear
SETTLE_SHARE = GATE_SHARE  # settling heeds the detections within a pin's gate
RESIDUAL_SHARE = 0.25  # a pin's lasting offset from its neighbourhood is at most this share of its spacing
RESIDUAL_GAIN = 0.3  # share of a pin's new offset from its neighbourhood taken into its lasting offset
SETTLED_PX = 0.1  # a prediction whose pins (95 %) move less than this in a settling round has settled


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

    The neutral lattice sets the tracking's scales: each pin's neighbours (Delaunay edges no longer than
    1.6 pin spacings), its local spacing (the median length of those edges, which the dome's projection
    shrinks towards the rim and pin jitter does not bias) and its gate, ``gate_px`` or GATE_SHARE of its
    local spacing: the furthest a detection may lie from where the pin is predicted and still be that pin.
    """

    def __init__(self, neutral_points: np.ndarray, *, gate_px: float = 0.0,
                 previous: np.ndarray | None = None, expected: int = 0) -> None:
        points = neutral_pins(np.asarray(neutral_points, dtype=np.float64).reshape(-1, 2), expected)
        self.spacing = pin_spacing(points)
        self.gate_px = gate_px if gate_px > 0 else GATE_SHARE * self.spacing
        self.neutral = self._ordered(points, previous)
        self.hood, self.local_spacing = lattice_neighbours(self.neutral, self.spacing)
        self.gates = np.full(len(points), gate_px) if gate_px > 0 else GATE_SHARE * self.local_spacing

    def _ordered(self, points: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
        """Canonical order, or the previous neutral's order when every pin matches it within the gate."""
        if previous is not None and len(previous) == len(points):
            match = assign(previous, points, self.gate_px)
            if np.all(match >= 0):
                return points[match]
        return points[canonical_order(points)]

    def sequence(self) -> PinSequence:
        """A new sequence of frames (one tap) starting from the neutral positions."""
        return PinSequence(self.neutral.copy(), self.gates, self.hood)


def lattice_neighbours(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Each pin's neighbourhood as a P×K index array (itself first, padded with P, an index past the last
    pin) and its local spacing (median length of its edges; ``spacing`` for a pin with none)."""
    limit = 1.6 * spacing
    edges: set[tuple[int, int]] = set()
    for tri in Delaunay(points).simplices:
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            if np.linalg.norm(points[a] - points[b]) <= limit:
                edges.add((int(min(a, b)), int(max(a, b))))
    lists: list[list[int]] = [[i] for i in range(len(points))]
    for a, b in sorted(edges):
        lists[a].append(b)
        lists[b].append(a)
    width = max(len(nb) for nb in lists)
    hood = np.full((len(points), width), len(points))
    local = np.full(len(points), spacing)
    for i, nb in enumerate(lists):
        hood[i, :len(nb)] = nb
        if len(nb) > 1:
            local[i] = float(np.median(np.linalg.norm(points[nb[1:]] - points[i], axis=1)))
    return hood, local


def hood_median(values: np.ndarray, hood: np.ndarray) -> np.ndarray:
    """Per pin, the median of ``values`` (P×2, NaN = unknown) over its neighbourhood; NaN where all are.
    (A sort of the few values per pin: np.nanmedian is far slower on many short rows.)"""
    padded = np.vstack([values, np.full((1, values.shape[1]), np.nan)])
    ordered = np.sort(padded[hood], axis=1)  # NaN last
    count = np.count_nonzero(np.isfinite(ordered), axis=1)
    lo = np.maximum(count - 1, 0) // 2
    hi = count // 2
    low = np.take_along_axis(ordered, lo[:, None, :], axis=1)[:, 0]
    high = np.take_along_axis(ordered, np.minimum(hi, ordered.shape[1] - 1)[:, None, :], axis=1)[:, 0]
    return np.where(count > 0, 0.5 * (low + high), np.nan)


class PinSequence:
    """One run of frames (a tap), each frame's detections matched one-to-one to the pins.

    Each pin is predicted from the neutral lattice, not from its own last detection, so neither a jitter
    step nor a wrong match is carried into the next frame: its neutral place, plus the frame's shake (when
    the rim measures it), plus its neighbourhood's median displacement in the last frame (the skin is
    continuous; a median of seven ignores one pin's jitter and a stray), plus its own lasting offset from
    that median, low-passed over frames (RESIDUAL_GAIN, at most RESIDUAL_SHARE of its spacing: the pin's
    steady difference from its neighbours, e.g. at an edge, without its frame-to-frame jitter).

    A frame in which every pin's nearest detection is near its prediction and no two share one is clear:
    those are the matches. Otherwise the prediction settles on the frame, up to SETTLE_ROUNDS times moved
    by its neighbourhood's median offset to its one-to-one matches (when that leaves some pin far from
    every detection, the prediction moved on by the last step, a steady press, is settled too and the
    nearer kept); then the detections are matched to it (``match``: a pin's squared distance to a
    detection within its gate, or its gate squared for none, so no blob goes to two pins and a missing
    blob is not filled by a chain of neighbours each taking the next one's), and REFINE_ROUNDS times
    predicted again from the matched neighbourhoods of this very frame and matched again. A pin with no
    match is NaN for that frame, never guessed."""

    def __init__(self, start: np.ndarray, gates: np.ndarray | float, hood: np.ndarray | None = None) -> None:
        self._rest = start.copy()
        self._field = np.zeros_like(start)
        self._residual = np.zeros_like(start)
        self._step = np.zeros_like(start)
        self._gates = np.broadcast_to(np.asarray(gates, dtype=np.float64), (len(start),)).copy()
        self._hood = np.arange(len(start))[:, None] if hood is None else hood

    def update(self, points: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
        """This frame's pins (P×2, canonical order; NaN rows where a pin was not found). ``shift`` (x, y
        px), the frame's camera shake against the neutral when it is known (register.py), moves every
        prediction with it; the pins' motion is followed without it."""
        offset = np.zeros(2) if shift is None else np.asarray(shift, dtype=np.float64)
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        points = points[np.isfinite(points).all(axis=1)]
        out = np.full_like(self._rest, np.nan)
        if len(points) == 0:
            return out
        tree = cKDTree(points)
        base = self._rest + self._field + self._residual + offset
        found_at = self._clear(tree, base)
        if found_at is None:
            found_at = self._matched(tree, points, base, offset)
        found = found_at >= 0
        out[found] = points[found_at[found]]
        moved = out - offset - self._rest
        field = hood_median(moved - self._residual, self._hood)
        field = np.where(np.isfinite(field), field, self._field)
        self._step = field - self._field
        self._field = field
        own = moved - field
        self._residual[found] += RESIDUAL_GAIN * (own[found] - self._residual[found])
        size = np.linalg.norm(self._residual, axis=1)
        cap = RESIDUAL_SHARE / GATE_SHARE * self._gates
        self._residual *= np.minimum(1.0, cap / np.maximum(size, 1e-12))[:, None]
        return out

    def _clear(self, tree: cKDTree, base: np.ndarray) -> np.ndarray | None:
        """The nearest detection of every pin when each lies within CLEAR_SHARE of the pin's gate from
        its prediction and no two pins share one (a frame with nothing to resolve), else None."""
        dist, idx = tree.query(base, distance_upper_bound=float(self._gates.max()))
        if not np.all(dist <= CLEAR_SHARE * self._gates) or len(np.unique(idx)) != len(idx):
            return None
        return idx

    def _matched(self, tree: cKDTree, points: np.ndarray, base: np.ndarray,
                 offset: np.ndarray) -> np.ndarray:
        """The assignment of a frame that needs resolving: the prediction settled (and, when some pin is
        left far from every detection, the steady press's too, the better kept), then matched and
        predicted again from the matched pins' neighbourhoods REFINE_ROUNDS times."""
        predicted = self._settle(tree, points, base)
        cost, complete = self._cost(tree, predicted)
        if not complete and self._step.any():
            steady = self._settle(tree, points, base + self._step)
            if self._cost(tree, steady)[0] < cost:
                predicted = steady
        found_at = match(predicted, points, self._gates, tree)
        for _ in range(REFINE_ROUNDS):
            moved = np.full_like(base, np.nan)
            found = found_at >= 0
            moved[found] = points[found_at[found]] - offset - self._rest[found]
            field = hood_median(moved - self._residual, self._hood)
            field = np.where(np.isfinite(field), field, predicted - offset - self._rest - self._residual)
            predicted = self._rest + offset + field + self._residual
            found_at = match(predicted, points, self._gates, tree)
        return found_at

    def _settle(self, tree: cKDTree, points: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """``predicted`` moved, round by round, by each neighbourhood's median offset to its one-to-one
        matches within SETTLE_SHARE of a local spacing (see the class docstring)."""
        out = predicted.copy()
        reach = SETTLE_SHARE / GATE_SHARE * self._gates
        for _ in range(SETTLE_ROUNDS):
            idx = match(out, points, reach, tree)
            near = idx >= 0
            offset = np.full_like(out, np.nan)
            offset[near] = points[idx[near]] - out[near]
            move = np.nan_to_num(hood_median(offset, self._hood))
            out += move
            if np.percentile(np.abs(move), 95) < SETTLED_PX:
                break
        return out

    def _cost(self, tree: cKDTree, predicted: np.ndarray) -> tuple[float, bool]:
        """Sum over pins of the squared distance to the nearest detection, capped at the gate squared, and
        whether every pin has a detection within half its gate."""
        dist, _ = tree.query(predicted, distance_upper_bound=float(self._gates.max()))
        return float(np.sum(np.minimum(dist, self._gates) ** 2)), bool(np.all(dist <= 0.5 * self._gates))


def match(predicted: np.ndarray, points: np.ndarray, gates: np.ndarray,
          tree: cKDTree | None = None) -> np.ndarray:
    """For each pin, the index of its detection in ``points`` or −1: the one-to-one assignment of least
    total cost, a pin's squared distance to a detection within its gate or its gate squared unmatched.

    Exact and cheap: a pin whose candidates (detections within its gate) no other pin has takes the
    nearest; only pins that share a candidate with another pin are solved together (linear_sum_assignment
    on them, their candidates and one "unmatched" column each). ``tree``: ``points``' cKDTree if built."""
    out = np.full(len(predicted), -1)
    pairs = cKDTree(predicted).sparse_distance_matrix(tree or cKDTree(points), float(gates.max()),
                                                      output_type="ndarray")
    pairs = pairs[pairs["v"] <= gates[pairs["i"]]]
    if len(pairs) == 0:
        return out
    claims = np.bincount(pairs["j"], minlength=len(points))
    shared_rows = np.unique(pairs["i"][claims[pairs["j"]] > 1])
    mixed = np.isin(pairs["i"], shared_rows)
    alone = pairs[~mixed]
    alone = alone[np.lexsort((alone["v"], alone["i"]))]
    first = np.r_[True, alone["i"][1:] != alone["i"][:-1]] if len(alone) else np.zeros(0, bool)
    out[alone["i"][first]] = alone["j"][first]
    group = pairs[mixed]
    if len(group):
        rows = shared_rows
        cols = np.unique(group["j"])
        cost = np.full((len(rows), len(cols) + len(rows)), _FAR)
        cost[np.searchsorted(rows, group["i"]), np.searchsorted(cols, group["j"])] = group["v"] ** 2
        cost[np.arange(len(rows)), len(cols) + np.arange(len(rows))] = gates[rows] ** 2
        r, c = linear_sum_assignment(cost)
        real = c < len(cols)
        out[rows[r[real]]] = cols[c[real]]
    return out
