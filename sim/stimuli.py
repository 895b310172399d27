"""Stimuli the simulated TacTip can touch: the paper's four built-ins and user outlines from JSON.

Placement convention (every stimulus, built-in or user): the start point is at the work-frame origin
(0, 0) and the outline is rotated so that, at the start, going anticlockwise around the object means
moving in +y. The object therefore lies on the -x side of the start (its inside), free space on +x,
and z = 0 is the top of the stimulus at the start point (the table is at z = -height_mm).

User JSON format (optional fields take these defaults)::

    {"name": "disc", "outline_mm": [[x, y], ...], "height_mm": 10, "edge_radius_mm": 0.5,
     "compliance": 0.0, "start_mm": [x, y]}

``start_mm`` is any point on the outline (within 2 mm; a vertex is fine). Without it the trace starts
at ``default_start``: the middle of the longest stretch that is nearly straight within 10 mm either side
(turning by less than 10°), so never at a sharp vertex — mid-way along a triangle's longest side, a
rounded square's side; on an outline curved everywhere (a small disc), its least curved point.

Procedural stimuli (``edgetrace.sim.shapes``) load by name too: ``star:SEED``, ``polygon:SEED``,
``shape:SEED``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgetrace.shared.errors import ConfigError
from edgetrace.shared.keys import check_name

# top height (mm, work frame) of the stimulus at native points ``xy`` whose inside distance is ``sd``
TopFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]

MAX_POINTS = 5000
MAX_EXTENT_MM = 280.0
MIN_AREA_MM2 = 25.0
START_SNAP_MM = 2.0
DEFAULT_START_REACH_MM = 10.0  # a tap line and the first steps reach this far along the edge
DEFAULT_START_TURN = math.radians(10.0)
_OPTIONAL: dict[str, Any] = {"height_mm": 10.0, "edge_radius_mm": 0.5, "compliance": 0.0}
_FIELDS = {"name", "outline_mm", "start_mm", *_OPTIONAL}


@dataclasses.dataclass(frozen=True, eq=False)
class Stimulus:
    """A static planar object: a closed CCW outline in the work frame and the shape of its top."""

    name: str
    outline_mm: np.ndarray
    height_mm: float
    edge_radius_mm: float = 0.5
    compliance: float = 0.0
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(2))
    offset_mm: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    top: TopFunction | None = None
    max_rounding_mm: float = 0.0
    info: dict[str, Any] = dataclasses.field(default_factory=dict)  # a procedural shape's parameters

    def to_native(self, xy_work: np.ndarray) -> np.ndarray:
        """Work-frame points in the stimulus's own (native) coordinates."""
        return np.asarray(xy_work) @ self.rotation + self.offset_mm

    def top_mm(self, xy_work: np.ndarray, inside_mm: np.ndarray) -> np.ndarray:
        """Height of the top surface at work points ``xy_work`` lying ``inside_mm`` inside the outline."""
        if self.top is not None:
            return self.top(self.to_native(xy_work), inside_mm)
        return -rounding_drop(inside_mm, self.edge_radius_mm)

    @property
    def rounding_extent_mm(self) -> float:
        return max(self.edge_radius_mm, self.max_rounding_mm)


def rounding_drop(inside_mm: np.ndarray, radius_mm: float | np.ndarray) -> np.ndarray:
    """How far a quarter-round edge of ``radius_mm`` lies below the top, ``inside_mm`` from the outline."""
    rad = np.broadcast_to(np.asarray(radius_mm, dtype=float), np.shape(inside_mm))
    d = np.clip(inside_mm, 0.0, None)
    gap = np.clip(rad - d, 0.0, None)
    return rad - np.sqrt(np.clip(rad**2 - gap**2, 0.0, None))


# ---------------------------------------------------------------- outline checks and placement


def _area(outline: np.ndarray) -> float:
    x, y = outline[:, 0], outline[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _self_intersects(outline: np.ndarray) -> bool:
    """True if two non-adjacent edges of the closed polygon cross or touch."""
    a = outline
    b = np.roll(outline, -1, axis=0)
    n = len(a)

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    lo, hi = np.minimum(a, b), np.maximum(a, b)
    for i in range(n):
        j = np.arange(i + 2, n)
        if i == 0:
            j = j[j != n - 1]
        if len(j) == 0:
            continue
        box = np.all((lo[j] <= hi[i]) & (hi[j] >= lo[i]), axis=1)
        j = j[box]
        if len(j) == 0:
            continue
        o1 = orient(a[i], b[i], a[j])
        o2 = orient(a[i], b[i], b[j])
        o3 = orient(a[j], b[j], a[i])
        o4 = orient(a[j], b[j], b[i])
        if np.any((o1 * o2 <= 0) & (o3 * o4 <= 0)):
            return True
    return False


def check_outline(points: Any, field: str = "outline_mm") -> np.ndarray:
    """Validate a closed CCW simple polygon given as [[x, y], ...] mm; return it as N×2 float64."""
    try:
        outline = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("must be a list of [x, y] pairs of numbers", field=field) from None
    if outline.ndim != 2 or outline.shape[1] != 2:
        raise ConfigError(f"must be a list of [x, y] pairs; got shape {list(outline.shape)}", field=field)
    if not np.all(np.isfinite(outline)):
        raise ConfigError("every coordinate must be a finite number", field=field)
    if len(outline) > 1 and np.allclose(outline[0], outline[-1]):
        outline = outline[:-1]
    if len(outline) < 3:
        raise ConfigError(f"needs at least 3 distinct points; got {len(outline)}", field=field)
    if len(outline) > MAX_POINTS:
        raise ConfigError(f"at most {MAX_POINTS} points; got {len(outline)}", field=field)
    seg = np.linalg.norm(np.roll(outline, -1, axis=0) - outline, axis=1)
    if np.any(seg < 1e-6):
        i = int(np.argmin(seg))
        raise ConfigError(
            f"points {i} and {(i + 1) % len(outline)} coincide (a degenerate edge)", field=field
        )
    extent = outline.max(axis=0) - outline.min(axis=0)
    if np.any(extent > MAX_EXTENT_MM):
        raise ConfigError(f"must fit in {MAX_EXTENT_MM} mm; spans {extent.round(1).tolist()} mm", field=field)
    area = _area(outline)
    if abs(area) < MIN_AREA_MM2:
        raise ConfigError(
            f"encloses {abs(area):.2f} mm², less than {MIN_AREA_MM2} mm² (degenerate)", field=field
        )
    if _self_intersects(outline):
        raise ConfigError("must not cross or touch itself (a simple polygon)", field=field)
    if area < 0:
        raise ConfigError("must run counter-clockwise (its signed area is negative)", field=field)
    return outline


def _start_on_outline(outline: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert the projection of ``start`` onto the outline as vertex 0; return (outline, CCW tangent).

    A start on a vertex (within 1 µm, whichever of its two edges it was projected on) keeps that vertex
    as vertex 0, its tangent the bisector of the incoming and outgoing edges."""
    a = outline
    b = np.roll(outline, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", start - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    proj = a + t[:, None] * ab
    dist = np.linalg.norm(proj - start, axis=1)
    i = int(np.argmin(dist))
    if dist[i] > START_SNAP_MM:
        raise ConfigError(
            f"must lie on the outline (within {START_SNAP_MM} mm); it is {dist[i]:.2f} mm away",
            field="start_mm",
        )
    point = proj[i]
    seg_len = float(np.linalg.norm(ab[i]))
    vertex = i if t[i] * seg_len < 1e-6 else (i + 1) % len(a) if (1 - t[i]) * seg_len < 1e-6 else None
    if vertex is not None:  # at a vertex: tangent bisects the incoming and outgoing edges
        before, after = a[vertex] - a[vertex - 1], ab[vertex]
        tangent = before / np.linalg.norm(before) + after / np.linalg.norm(after)
        ring = np.roll(a, -vertex, axis=0)
    else:
        tangent = ab[i]
        order = np.r_[np.arange(i + 1, len(a)), np.arange(0, i + 1)]
        ring = np.vstack([point, a[order]])
    norm = float(np.linalg.norm(tangent))
    if norm < 1e-9:
        raise ConfigError("the outline doubles back at the start point", field="start_mm")
    return ring, tangent / norm


def _dense(outline: np.ndarray, step_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along the closed outline at most ``step_mm`` apart (every vertex among them), the arc length
    at each, and the turn (rad, + left) at each (0 between vertices)."""
    b = np.roll(outline, -1, axis=0)
    counts = np.maximum(1, np.ceil(np.linalg.norm(b - outline, axis=1) / step_mm).astype(int))
    pts = np.vstack(
        [outline[i] + (b[i] - outline[i]) * (np.arange(c)[:, None] / c) for i, c in enumerate(counts)]
    )
    seg = np.roll(pts, -1, axis=0) - pts
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.mod(heading - np.roll(heading, 1) + np.pi, 2 * np.pi) - np.pi
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(seg, axis=1))[:-1]]
    return pts, arc, turn


def default_start(outline: np.ndarray) -> np.ndarray:
    """Where a stimulus without ``start_mm`` starts: the middle of the longest stretch of the outline that
    is nearly straight (within a sensor's reach, ±DEFAULT_START_REACH_MM, it turns by less than
    DEFAULT_START_TURN), so never on or next to a sharp vertex; on an outline curved everywhere (a small
    disc), its least curved point. Ties go to the earliest point."""
    pts, arc, turn = _dense(outline, 0.5)
    total = arc[-1] + float(np.linalg.norm(pts[0] - pts[-1]))
    reach = DEFAULT_START_REACH_MM
    three = np.r_[arc - total, arc, arc + total]
    cum = np.r_[0.0, np.cumsum(np.tile(turn, 3))]
    lo = np.searchsorted(three, arc - reach, side="left")
    hi = np.searchsorted(three, arc + reach, side="right")
    bend = np.abs(cum[hi] - cum[lo])  # net turn within reach of each point
    straight = bend < DEFAULT_START_TURN
    if straight.all() or not straight.any():
        return pts[int(np.argmin(bend))]
    # runs of straight points, cyclic: rotate so the outline starts at a bent point
    first_bent = int(np.argmax(~straight))
    order = np.roll(np.arange(len(pts)), -first_bent)
    run_start, best, best_len = None, (0, 0), -1.0
    for k, idx in enumerate(np.r_[order, order[0]]):
        if straight[idx] and k < len(order):
            run_start = k if run_start is None else run_start
        elif run_start is not None:
            length = float(np.mod(arc[order[k - 1]] - arc[order[run_start]], total))
            if length > best_len:
                best, best_len = (run_start, k - 1), length
            run_start = None
    middle = np.mod(arc[order[best[0]]] + best_len / 2, total)
    j = int(np.searchsorted(arc, middle, side="right") - 1)
    nxt = pts[(j + 1) % len(pts)]
    seg_len = float(np.linalg.norm(nxt - pts[j]))
    frac = (middle - arc[j]) / seg_len if seg_len > 0 else 0.0
    return pts[j] + frac * (nxt - pts[j])


def place(outline: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outline in the work frame (start at 0, CCW tangent +y) and the (rotation, offset) back to native."""
    ring, tangent = _start_on_outline(outline, start)
    origin = ring[0].copy()
    # rotation R maps native directions to work directions: R @ tangent = (0, 1)
    ang = math.atan2(tangent[1], tangent[0])
    rot = math.pi / 2 - ang
    c, s = math.cos(rot), math.sin(rot)
    r = np.array([[c, -s], [s, c]])
    work = (ring - origin) @ r.T
    # native = work @ r + origin  (r orthonormal: inverse is r.T, applied on the right as @ r)
    return work, r, origin


# ---------------------------------------------------------------- built-in stimuli


def circle() -> Stimulus:
    """The authors' own disc: radius 53 mm, 10 mm high, 0.5 mm edge rounding."""
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    outline = 53.0 * np.c_[np.cos(a), np.sin(a)]
    return _make("circle", outline, outline[0], height=10.0, edge_radius=0.5)


def flower() -> Stimulus:
    """Five petals, 110 mm across: r = 47.5 + 7.5 cos 5θ, tightest radius of curvature ~11-12 mm."""
    a = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    r = 47.5 + 7.5 * np.cos(5 * a)
    outline = np.c_[r * np.cos(a), r * np.sin(a)]
    return _make("flower", outline, outline[0], height=10.0, edge_radius=0.5)


def foam_brick() -> Stimulus:
    """The YCB foam brick's 75 × 50 mm footprint, 50 mm high, soft (compliance 0.6), slightly rounded."""
    hx, hy = 37.5, 25.0
    side = np.linspace(-1, 1, 76)[:-1]
    outline = np.vstack(
        [
            np.c_[hx * side, np.full_like(side, -hy)],
            np.c_[np.full_like(side, hx), hy * side],
            np.c_[-hx * side, np.full_like(side, hy)],
            np.c_[np.full_like(side, -hx), -hy * side],
        ]
    )
    return _make("foam_brick", outline, np.array([0.0, -hy]), height=50.0, edge_radius=1.5, compliance=0.6)


BANANA_SPINE_MM = 130.0
BANANA_HALF_ANGLE = math.radians(40.0)
BANANA_HALF_WIDTH_MM = 19.0
BANANA_HEIGHT_MM = 36.0
BANANA_DROP_MM = 3.0  # the ends stay within the tap depth: a shallower slope, still touched
BANANA_INNER_ROUND_MM = 9.0


def _banana_param(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t in 0..1 along the spine, lateral offset from the spine, + towards the sharp outer side)."""
    ang = np.arctan2(xy[..., 1], xy[..., 0])
    t = np.clip((ang - (math.pi / 2 - BANANA_HALF_ANGLE)) / (2 * BANANA_HALF_ANGLE), 0.0, 1.0)
    return t, np.hypot(xy[..., 0], xy[..., 1]) - BANANA_SPINE_MM


def _banana_top(xy_native: np.ndarray, inside_mm: np.ndarray) -> np.ndarray:
    """Top falls toward the ends; the sharp outer edge rounds into a slope there; round inner side."""
    t, lateral = _banana_param(xy_native)
    end = np.abs(2 * t - 1)
    drop = BANANA_DROP_MM * end**3
    outer_radius = 0.5 + 9.0 * end**2
    radius = np.where(lateral >= 0, outer_radius, BANANA_INNER_ROUND_MM)
    return -drop - rounding_drop(inside_mm, radius)


def banana() -> Stimulus:
    """A YCB-like banana: ~180 mm crescent, sharp convex edge, rounded ends, top falling toward the ends."""
    t = np.linspace(0, 1, 400)
    half = BANANA_HALF_WIDTH_MM * np.sin(np.pi * t) ** 0.5
    ang = math.pi / 2 - BANANA_HALF_ANGLE + 2 * BANANA_HALF_ANGLE * t
    outer = np.c_[(BANANA_SPINE_MM + half) * np.cos(ang), (BANANA_SPINE_MM + half) * np.sin(ang)]
    inner = np.c_[(BANANA_SPINE_MM - half) * np.cos(ang), (BANANA_SPINE_MM - half) * np.sin(ang)][::-1]
    outline = np.vstack([outer, inner[1:-1]])
    start = np.array([0.0, BANANA_SPINE_MM + BANANA_HALF_WIDTH_MM])
    return _make(
        "banana",
        outline,
        start,
        height=BANANA_HEIGHT_MM,
        edge_radius=0.5,
        top=_banana_top,
        max_rounding=max(9.5, BANANA_INNER_ROUND_MM),
    )


BUILT_IN: dict[str, Callable[[], Stimulus]] = {
    "circle": circle,
    "flower": flower,
    "foam_brick": foam_brick,
    "brick": foam_brick,
    "banana": banana,
}


def _make(
    name: str,
    outline: np.ndarray,
    start: np.ndarray,
    *,
    height: float,
    edge_radius: float,
    compliance: float = 0.0,
    top: TopFunction | None = None,
    max_rounding: float = 0.0,
) -> Stimulus:
    checked = check_outline(outline)
    work, rot, offset = place(checked, np.asarray(start, dtype=float))
    return Stimulus(
        name=name,
        outline_mm=work,
        height_mm=height,
        edge_radius_mm=edge_radius,
        compliance=compliance,
        rotation=rot,
        offset_mm=offset,
        top=top,
        max_rounding_mm=max_rounding,
    )


# ---------------------------------------------------------------- user stimuli


def _number(doc: dict[str, Any], field: str, lo: float, hi: float, *, lo_open: bool = False) -> float:
    value = doc.get(field, _OPTIONAL[field])
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"must be a finite number; got {value!r}", field=field)
    bad_lo = value <= lo if lo_open else value < lo
    if bad_lo or value > hi:
        left = "(" if lo_open else "["
        raise ConfigError(f"must be in {left}{lo}, {hi}]; got {value}", field=field)
    return float(value)


def from_dict(doc: Any) -> Stimulus:
    """A user stimulus from its parsed JSON document; every problem names its field."""
    if not isinstance(doc, dict):
        raise ConfigError(f"a stimulus must be a JSON object; got {type(doc).__name__}")
    unknown = sorted(set(doc) - _FIELDS)
    if unknown:
        raise ConfigError(f"unknown field(s); allowed are {sorted(_FIELDS)}", field=unknown[0])
    for field in ("name", "outline_mm"):
        if field not in doc:
            raise ConfigError("is required", field=field)
    name = doc["name"]
    if not isinstance(name, str):
        raise ConfigError(f"must be a string; got {name!r}", field="name")
    try:
        check_name(name, "name")
    except Exception as exc:
        raise ConfigError(str(exc), field="name") from None
    outline = check_outline(doc["outline_mm"])
    height = _number(doc, "height_mm", 0.0, 100.0, lo_open=True)
    edge = _number(doc, "edge_radius_mm", 0.0, 10.0)
    if edge > height:
        raise ConfigError(f"must not exceed height_mm ({height}); got {edge}", field="edge_radius_mm")
    compliance = _number(doc, "compliance", 0.0, 0.9)
    start = np.asarray(doc.get("start_mm", default_start(outline).tolist()), dtype=object)
    if start.shape != (2,) or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in start):
        raise ConfigError(f"must be [x, y] in mm; got {doc.get('start_mm')!r}", field="start_mm")
    start_xy = start.astype(np.float64)
    if not np.all(np.isfinite(start_xy)):
        raise ConfigError("must be finite", field="start_mm")
    return _make(name, outline, start_xy, height=height, edge_radius=edge, compliance=compliance)


def from_json(text: str, source: str = "stimulus") -> Stimulus:
    """A user stimulus from JSON text."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{source} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    try:
        return from_dict(doc)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc.message}", field=exc.field) from None


def load(name_or_path: str | Path) -> Stimulus:
    """A built-in stimulus by name (circle, flower, foam_brick, banana), a procedural one (``star:SEED``,
    ``polygon:SEED``, ``shape:SEED``; see edgetrace.sim.shapes) or a user JSON file by path."""
    from edgetrace.sim import shapes

    key = str(name_or_path)
    if key in BUILT_IN:
        return BUILT_IN[key]()
    if shapes.is_spec(key):
        return shapes.load(key)
    path = Path(key)
    if path.suffix.lower() != ".json" and not path.exists():
        raise ConfigError(
            f"unknown stimulus {key!r}: built-ins are {sorted(BUILT_IN)}, procedural ones star:SEED, "
            "polygon:SEED or shape:SEED, or give a .json file",
            field="stimulus",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read stimulus file {key!r}: {exc}", field="stimulus") from None
    return from_json(text, source=str(path))
