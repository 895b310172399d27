"""The shape family: procedural stimuli from a seed, loaded by name like the built-ins.

    star:SEED      a smooth star-shaped outline r(θ) = R (1 + Σ a_k cos(kθ + φ_k)), k = 2…6 (lobes, and
                   concave stretches between them when the terms are strong)
    polygon:SEED   a 4–7-sided polygon, convex corners of 60°–160°, some with a concave (reflex) corner
    shape:SEED     one or the other, chosen by the seed
    …@vertex, …@mid, …@concave   force the kind of start (else the seed picks one the shape has)

Every draw is checked: a simple counter-clockwise outline (edgetrace.sim.stimuli.check_outline), within the
sim's workspace with room for the sensor round it, edges of at least 15 mm (three 5 mm steps), a concave
curvature radius of at least 8 mm, and a perimeter of 150–650 mm (30–130 steps of 5 mm). Edge radius
0–3 mm, height 5–30 mm, compliance 0–0.8. ``Stimulus.info`` (and the sim's Truth) records the draw.
"""

from __future__ import annotations

import re

import numpy as np

from edgetrace.shared.errors import ConfigError
from edgetrace.sim.stimuli import Stimulus, _make, check_outline

SPEC = re.compile(r"^(?P<kind>star|polygon|shape):(?P<seed>\d{1,18})(?:@(?P<start>vertex|mid|concave))?$")
STARTS = ("vertex", "mid", "concave")
MIN_EDGE_MM = 15.0
MIN_CONCAVE_RADIUS_MM = 8.0
PERIMETER_MM = (150.0, 650.0)
REACH_MM = 125.0  # the outline stays this far inside the ±150 mm workspace: the sensor's 20 mm and a margin
ATTEMPTS = 2000


def is_spec(text: str) -> bool:
    """Whether ``text`` names a procedural stimulus (star:SEED, polygon:SEED, shape:SEED, optional @start)."""
    return SPEC.match(text.strip()) is not None


def load(spec: str) -> Stimulus:
    """The stimulus ``spec`` names; ConfigError (field "stimulus") if it is malformed."""
    m = SPEC.match(spec.strip())
    if m is None:
        raise ConfigError(f"a procedural stimulus is star:SEED, polygon:SEED or shape:SEED, optionally "
                          f"@vertex, @mid or @concave; got {spec!r}", field="stimulus")
    kind, seed, start = m["kind"], int(m["seed"]), m["start"]
    if kind == "shape":
        kind = "star" if np.random.default_rng([0x5A, seed]).random() < 0.5 else "polygon"
    return star(seed, start) if kind == "star" else polygon(seed, start)


def _rng(kind: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([0x5A7E, len(kind), seed]))


def _material(rng: np.random.Generator) -> dict[str, float]:
    height = float(rng.uniform(5.0, 30.0))
    return {"height_mm": height, "edge_radius_mm": float(min(rng.uniform(0.0, 3.0), height)),
            "compliance": float(rng.uniform(0.0, 0.8))}


def _turns(outline: np.ndarray) -> np.ndarray:
    """Turn (rad, + left) at each vertex of a closed outline."""
    seg = np.roll(outline, -1, axis=0) - outline
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    return np.mod(heading - np.roll(heading, 1) + np.pi, 2 * np.pi) - np.pi


def _fits(outline: np.ndarray) -> bool:
    """Within reach of the workspace whatever the start (the outline's span), perimeter sensible."""
    span = outline.max(axis=0) - outline.min(axis=0)
    perimeter = float(np.sum(np.linalg.norm(np.roll(outline, -1, axis=0) - outline, axis=1)))
    return bool(np.all(span <= REACH_MM) and PERIMETER_MM[0] <= perimeter <= PERIMETER_MM[1])


def _valid(outline: np.ndarray) -> bool:
    try:
        check_outline(outline)
    except ConfigError:
        return False
    return _fits(outline)


def star(seed: int, start: str | None = None) -> Stimulus:
    """A smooth star-shaped outline from ``seed`` (see the module docstring); ``start`` vertex = a lobe's
    tip (the outline's sharpest convex point), mid = its straightest point, concave = the middle of a
    concave stretch (when it has one)."""
    rng = _rng("star", seed)
    theta = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    for _ in range(ATTEMPTS):
        radius = float(rng.uniform(30.0, 52.0))
        ks = np.arange(2, 7)
        amp = rng.uniform(0.0, 1.0, ks.size) ** 2 * rng.uniform(0.05, 0.35) / ks**0.5
        phase = rng.uniform(0.0, 2 * np.pi, ks.size)
        r = radius * (1.0 + np.sum(amp[:, None] * np.cos(ks[:, None] * theta + phase[:, None]), axis=0))
        if r.min() <= 5.0:
            continue
        outline = np.c_[r * np.cos(theta), r * np.sin(theta)]
        kappa = _curvature(outline)
        if kappa.min() < -1.0 / MIN_CONCAVE_RADIUS_MM or not _valid(outline):
            continue
        kind = start or str(rng.choice(STARTS if kappa.min() < -1e-3 else STARTS[:2]))
        point = _star_start(outline, kappa, kind)
        info = {"family": "star", "seed": seed, "radius_mm": radius, "amplitudes": amp.tolist(),
                "phases": phase.tolist(), "start": kind, **_material(rng)}
        return _stimulus(f"star-{seed}", outline, point, info)
    raise ConfigError(f"star:{seed}: no valid outline in {ATTEMPTS} draws", field="stimulus")


def _curvature(outline: np.ndarray) -> np.ndarray:
    """Signed curvature (1/mm, + convex) at each point of a densely sampled closed outline."""
    d1 = (np.roll(outline, -1, 0) - np.roll(outline, 1, 0)) / 2
    d2 = np.roll(outline, -1, 0) - 2 * outline + np.roll(outline, 1, 0)
    return (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3


def _star_start(outline: np.ndarray, kappa: np.ndarray, kind: str) -> np.ndarray:
    if kind == "vertex":
        return outline[int(np.argmax(kappa))]
    if kind == "concave":
        if kappa.min() >= 0:
            raise ConfigError("this star has no concave stretch to start in", field="stimulus")
        return outline[int(np.argmin(kappa))]
    return outline[int(np.argmin(np.abs(kappa)))]


def polygon(seed: int, start: str | None = None) -> Stimulus:
    """A polygon from ``seed`` (see the module docstring); ``start`` vertex = its sharpest corner, mid =
    the middle of its longest edge, concave = a third of the way along an edge into a reflex corner."""
    rng = _rng("polygon", seed)
    for _ in range(ATTEMPTS):
        sides = int(rng.integers(4, 8))
        concave = sides >= 5 and rng.random() < 0.5
        scale = float(rng.uniform(35.0, 60.0))
        step = 2 * np.pi / sides
        angles = np.sort(rng.uniform(0, step, sides) * 0.8 + np.arange(sides) * step)
        radii = scale * rng.uniform(0.55, 1.0, sides)
        if concave:
            radii[int(rng.integers(sides))] *= rng.uniform(0.35, 0.6)
        outline = np.c_[radii * np.cos(angles), radii * np.sin(angles)]
        interior = np.degrees(np.pi - _turns(outline))
        convex = interior < 180
        edges = np.linalg.norm(np.roll(outline, -1, axis=0) - outline, axis=1)
        if (np.any((interior[convex] < 60) | (interior[convex] > 160)) or np.any(interior[~convex] > 300)
                or edges.min() < MIN_EDGE_MM or concave == bool(convex.all()) or not _valid(outline)):
            continue
        kind = start or str(rng.choice(STARTS if concave else STARTS[:2]))
        point = _polygon_start(outline, interior, edges, kind)
        info = {"family": "polygon", "seed": seed, "corners_deg": interior.tolist(), "start": kind,
                **_material(rng)}
        return _stimulus(f"polygon-{seed}", outline, point, info)
    raise ConfigError(f"polygon:{seed}: no valid outline in {ATTEMPTS} draws", field="stimulus")


def _polygon_start(outline: np.ndarray, interior: np.ndarray, edges: np.ndarray, kind: str) -> np.ndarray:
    n = len(outline)
    if kind == "vertex":
        convex = np.where(interior < 180, interior, np.inf)
        return outline[int(np.argmin(convex))]
    if kind == "concave":
        reflex = np.flatnonzero(interior > 180)
        if len(reflex) == 0:
            raise ConfigError("this polygon has no concave corner to start next to", field="stimulus")
        j = int(reflex[0])
        before = outline[(j - 1) % n]
        return before + (outline[j] - before) * (2.0 / 3.0)
    i = int(np.argmax(edges))
    return (outline[i] + outline[(i + 1) % n]) / 2


def _stimulus(name: str, outline: np.ndarray, start: np.ndarray, info: dict) -> Stimulus:
    st = _make(name, outline, start, height=info["height_mm"], edge_radius=info["edge_radius_mm"],
               compliance=info["compliance"])
    return Stimulus(name=st.name, outline_mm=st.outline_mm, height_mm=st.height_mm,
                    edge_radius_mm=st.edge_radius_mm, compliance=st.compliance, rotation=st.rotation,
                    offset_mm=st.offset_mm, info=info)


def family(seeds: range | list[int], kind: str = "shape") -> list[Stimulus]:
    """Stimuli ``kind:SEED`` for each seed (a benchmark's shapes)."""
    if kind not in ("shape", "star", "polygon"):
        raise ConfigError(f"kind must be shape, star or polygon; got {kind!r}", field="stimulus")
    return [load(f"{kind}:{seed}") for seed in seeds]

