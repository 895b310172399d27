"""The improved policy's data-efficiency rules on the real simulator and model: a line the model already
explains is not added (its edge is still used), and a tap that barely touches counts as grazing."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from services.coordinator.policy import ContourFollower, _Frame
from services.coordinator.rig import LocalRig
from services.coordinator.settings import PolicySettings
from shared.rig_messages import Pose

sim_rig = pytest.importorskip("sim.rig")
online = pytest.importorskip("services.model.online")


def _bootstrapped(sim: Any, skip: bool) -> tuple[ContourFollower, Any]:
    model = online.OnlineModel()
    settings = PolicySettings.improved(step_mm=10.0, taps_per_line=11, skip_explained=skip)
    follower = ContourFollower(LocalRig(sim), model, settings)
    follower._bootstrap()
    return follower, model


@pytest.mark.parametrize("skip", [True, False])
def test_a_line_the_model_already_explains_is_not_added(skip: bool) -> None:
    with sim_rig.SimRig("circle", seed=3) as sim:
        follower, model = _bootstrapped(sim, skip)
        first = follower.record.lines[0]
        assert first.added
        revision = model.revision
        # the same line again, where the model was just taught: it predicts these taps already
        frame = _Frame(np.array(first.centre), np.array(first.direction), follower._theta)
        edge, contact = follower._collect_line(frame, 1, "line")
    again = follower.record.lines[-1]
    assert contact == "edge" and again.bracketed
    assert again.added is not skip and (model.revision == revision) is skip
    assert abs(float(np.dot(edge - np.array(first.centre), np.array(first.direction))) - first.edge_mm) < 1.0


def test_a_tap_that_barely_touches_is_grazing_and_one_on_the_edge_is_not() -> None:
    with sim_rig.SimRig("circle", seed=5) as sim:
        follower, _ = _bootstrapped(sim, True)
        edge = follower._edges[0]
        outward = np.array(follower.record.lines[0].direction)
        on = follower._tap(Pose(x_mm=float(edge[0]), y_mm=float(edge[1]), theta_rad=follower._theta), "t", 1)
        out = edge + 8.0 * outward  # the dome still touches the edge with its side
        off = follower._tap(Pose(x_mm=float(out[0]), y_mm=float(out[1]), theta_rad=follower._theta), "t", 1)
    assert not follower._grazing(on)
    assert follower._grazing(off)
