"""Fixtures of the sim tests: rigs over a straight-edged square, noisy (default noise) and noiseless."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sim_helpers import square

from edgetrace.sim.rig import SimRig, SimSettings


@pytest.fixture(scope="module")
def noisy() -> Iterator[SimRig]:
    with SimRig(square(), seed=11) as rig:
        yield rig


@pytest.fixture(scope="module")
def clean() -> Iterator[SimRig]:
    with SimRig(square(), seed=11, settings=SimSettings(noise_scale=0.0)) as rig:
        yield rig
