"""Synthetic TacTip frames for tests that must not wait for the simulator: 127 bright blurred dots on a
hexagonal lattice, seen through a dome (outer rings compressed), on a dark uneven background with noise."""

from __future__ import annotations

import numpy as np


def hex_pins(width: int, height: int, *, rings: int = 6, rotation: float = 0.1) -> np.ndarray:
    """127 pin centres (x, y) px of a hex lattice of ``rings`` rings, compressed radially like a dome."""
    span = range(-rings, rings + 1)
    axial = [(q, r) for q in span for r in span if abs(q + r) <= rings]
    pts = np.array([(q + r / 2.0, r * np.sqrt(3) / 2.0) for q, r in axial])
    c, s = np.cos(rotation), np.sin(rotation)
    pts = pts @ np.array([[c, -s], [s, c]]).T
    rho = np.linalg.norm(pts, axis=1)
    dome = np.where(rho > 0, np.sin(rho / (rings * 1.25)) * rings * 1.25 / np.maximum(rho, 1e-9), 1.0)
    scale = 0.42 * min(width, height) / rings
    return pts * dome[:, None] * scale + np.array([width / 2.0, height / 2.0])


def render(pins: np.ndarray, width: int, height: int, *, rng: np.random.Generator,
           sigma: float | None = None, noise: float = 3.0) -> np.ndarray:
    """A uint8 frame of Gaussian dots at ``pins`` (sub-pixel) on a vignetted background with noise."""
    sigma = sigma or 0.012 * min(width, height)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    r2 = ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / (0.5 * min(width, height)) ** 2
    img = 25.0 + 20.0 * np.exp(-r2) + 8.0 * np.sin(xx / 37.0) * np.cos(yy / 23.0)
    half = int(np.ceil(4 * sigma))
    for x, y in pins:
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        x0, x1 = max(int(x) - half, 0), min(int(x) + half + 2, width)
        y0, y1 = max(int(y) - half, 0), min(int(y) + half + 2, height)
        if x0 >= x1 or y0 >= y1:
            continue
        gx = np.exp(-((np.arange(x0, x1) - x) ** 2) / (2 * sigma**2))
        gy = np.exp(-((np.arange(y0, y1) - y) ** 2) / (2 * sigma**2))
        img[y0:y1, x0:x1] += 200.0 * np.outer(gy, gx)
    img += rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def press(pins: np.ndarray, depth: float, *, centre: tuple[float, float] | None = None,
          spread: float = 60.0, amplitude: float = 8.0) -> np.ndarray:
    """Pins pushed radially away from ``centre`` by a Gaussian bump of ``depth`` in [0, 1]: a tap."""
    c = np.asarray(centre if centre is not None else pins.mean(axis=0))
    d = pins - c
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    bump = amplitude * depth * np.exp(-(dist**2) / (2 * spread**2))
    return pins + bump * d / np.maximum(dist, 1e-9) * np.minimum(dist / 10.0, 1.0)


def tap_frames(width: int, height: int, *, frames: int = 12, seed: int = 0,
               centre: tuple[float, float] | None = None) -> tuple[list[np.ndarray], np.ndarray]:
    """A synthetic tap: frame images and the true pin centres (F×127×2), frame 0 out of contact."""
    rng = np.random.default_rng(seed)
    base = hex_pins(width, height)
    depths = np.sin(np.linspace(0.0, np.pi, frames)) ** 2
    truth = np.stack([press(base, d, centre=centre) + rng.normal(0, 0.05, base.shape) for d in depths])
    return [render(p, width, height, rng=rng) for p in truth], truth
