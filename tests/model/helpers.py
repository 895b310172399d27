"""Synthetic lines for model tests: a reference tap and lines crossing a straight edge."""

from __future__ import annotations

import numpy as np

from edgetrace.services.model.synthetic import EdgeSensor

POSITIONS = np.linspace(-10.0, 10.0, 21)
LINES = ((1.3, 0.0), (-2.1, 0.35), (0.8, -0.35))


def sensor(seed: int = 7) -> EdgeSensor:
    return EdgeSensor(noise_px=1.0, seed=seed)


def lines(s: EdgeSensor, count: int = 2) -> list[np.ndarray]:
    return [s.line(POSITIONS, edge, angle) for edge, angle in LINES[:count]]


def probes(s: EdgeSensor, count: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Test taps at known r (angle 0) and their r."""
    r = np.linspace(-7.0, 7.0, count)
    return np.array([s.tap(float(v)) for v in r]), r
