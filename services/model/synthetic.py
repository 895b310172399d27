"""A smooth synthetic TacTip edge response, for tests and benchmarks that must not depend on the simulator.

127 pins (or any count: ``hex_pins``) on a hexagonal grid in a 10 mm disc; a straight edge at signed
distance r from the centre (along the line of travel), turned by ``angle`` to the line's normal. Pins
over the object are pushed outward (a radial bulge) and sheared away from the edge in a band about it;
``height`` scales both. Gaussian pixel noise of ``noise_px`` per taxel, like the rig's ~1 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PINS = 127  # the standard TacTip's
RADIUS_MM = 10.0
EDGE_WIDTH_MM = 1.5
SHEAR_PX = 5.0
BULGE_PX = 4.0


def hex_pins(count: int = PINS, radius_mm: float = RADIUS_MM) -> np.ndarray:
    """``count`` pin positions (x, y mm) of a hexagonal grid, nearest the centre first (taps of 2 × count
    taxels); the grid searched reaches well past the disc of ``count`` points, so a count's pins do not
    depend on it."""
    if count < 2:
        raise ValueError(f"a tip needs at least 2 pins; got {count}")
    rings = math.isqrt(count) + 1
    span = range(-rings, rings + 1)
    pts = [(i + 0.5 * j, j * math.sqrt(3) / 2) for i in span for j in span]
    arr = np.array(sorted(pts, key=lambda p: (round(p[0] ** 2 + p[1] ** 2, 9), p[1], p[0]))[:count])
    return arr * radius_mm / float(np.max(np.hypot(arr[:, 0], arr[:, 1])))


@dataclass
class EdgeSensor:
    """Taps of a straight edge; ``rng`` seeded for reproducible noise."""

    noise_px: float = 1.0
    seed: int = 0
    pins: np.ndarray = field(default_factory=hex_pins)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def mean_tap(self, r_mm: float, angle_rad: float = 0.0, height: float = 1.0) -> np.ndarray:
        """Noise-free taxels [dx(pins), dy(pins)] px at distance ``r_mm`` along the line from the edge."""
        normal = np.array([math.cos(angle_rad), math.sin(angle_rad)])
        s = self.pins @ normal + r_mm * math.cos(angle_rad)
        contact = 1.0 / (1.0 + np.exp(-s / EDGE_WIDTH_MM))
        shear = 4.0 * SHEAR_PX * height * contact * (1.0 - contact)
        disp = shear[:, None] * normal + (BULGE_PX * height * contact)[:, None] * self.pins / RADIUS_MM
        return np.concatenate([disp[:, 0], disp[:, 1]])

    def tap(self, r_mm: float, angle_rad: float = 0.0, height: float = 1.0) -> np.ndarray:
        """One noisy tap."""
        noise = self.rng.normal(0.0, self.noise_px, 2 * len(self.pins))
        return self.mean_tap(r_mm, angle_rad, height) + noise

    def line(self, positions_mm: np.ndarray, edge_mm: float, angle_rad: float = 0.0,
             height: float = 1.0) -> np.ndarray:
        """Noisy taps (k × 2·pins) at ``positions_mm`` along a line that crosses the edge at ``edge_mm``."""
        return np.array([self.tap(float(p) - edge_mm, angle_rad, height) for p in positions_mm])
