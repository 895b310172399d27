"""Helpers of the sim tests: taxels as the pins service computes them, a straight-edged square."""

from __future__ import annotations

import numpy as np

from edgetrace.sim import stimuli
from edgetrace.sim.rig import SimTap

SQUARE = {"name": "square", "outline_mm": [[0, -60], [0, 60], [-120, 60], [-120, -60]], "start_mm": [0, 0]}


def taxels(tap: SimTap) -> np.ndarray:
    """[dx(127), dy(127)] px relative to the tap's first frame, at the frame where mean displacement peaks
    (as the pins service computes them), from the true pin centres."""
    disp = tap.pins_px - tap.pins_px[0]
    peak = int(np.argmax(np.linalg.norm(disp, axis=2).mean(axis=1)))
    return np.r_[disp[peak, :, 0], disp[peak, :, 1]]


def square(**changes: object) -> stimuli.Stimulus:
    """A 120 mm square whose start (0, 0) is mid-way along its straight +x edge."""
    return stimuli.from_dict({**SQUARE, **changes})
