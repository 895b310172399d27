"""The ``default`` sensor is today's, exactly: the same frames and pins for the same seed as main gave
before the sensor family existed (recorded at 02c3cca in data/default_sensor_main.json), the paper
figures' sensor."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from sim_helpers import taxels

from edgetrace.shared.rig_messages import Pose
from edgetrace.sim.rig import SimRig, SimSettings

RECORDED = json.loads((Path(__file__).parent / "data" / "default_sensor_main.json").read_text())


def _digest(arrays: list[np.ndarray]) -> str:
    return hashlib.sha256(b"".join(a.tobytes() for a in arrays)).hexdigest()


@pytest.mark.parametrize("key", sorted(RECORDED))
@pytest.mark.parametrize("how", ["implicit", "named"])
def test_default_sensor_reproduces_main_exactly(key: str, how: str) -> None:
    stimulus, seed = key.split(":")
    want = RECORDED[key]
    extra = {} if how == "implicit" else {"sensor": "default"}
    with SimRig(stimulus, seed=int(seed), settings=SimSettings(**extra)) as rig:
        assert _digest([rig.neutral().frames[0]]) == want["neutral_sha256"]
        for (x, y, t), rec in zip(want["poses"], want["taps"], strict=True):
            tap = rig.tap(Pose(x_mm=x, y_mm=y, theta_rad=t))
            assert [tap.pose.x_mm, tap.pose.y_mm, tap.pose.theta_rad] == rec["pose"]
            assert tap.depth_mm == rec["depth_mm"]
            assert np.array_equal(taxels(tap).round(9), np.array(rec["taxels"]))
            assert hashlib.sha256(tap.pins_px.tobytes()).hexdigest() == rec["pins_sha256"]
            assert _digest(tap.frames) == rec["frames_sha256"]
