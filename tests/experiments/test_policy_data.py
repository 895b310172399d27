"""The improved policy's data-efficiency rules on the real simulator and model, through public
interfaces only: a line the model already explains is not added, and the bootstrap's measured levels
tell a tap on the edge from one that only grazes the object."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.experiments.local import LocalRig
from edgetrace.services.coordinator import core
from edgetrace.services.coordinator.actions import AddLine, Explained, LocalisationView, Turn
from edgetrace.services.coordinator.presets import preset
from edgetrace.services.coordinator.rules import TurnRecovery
from edgetrace.services.coordinator.trace import TraceState
from edgetrace.shared.rig_messages import Pose

sim_rig = pytest.importorskip("edgetrace.sim.rig")
online = pytest.importorskip("edgetrace.services.model.online")
IMPROVED = preset("improved", taps_per_line=11)


def _line(rig: LocalRig, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Taps over ±10 mm along ``normal`` through the start (the circle's edge), and their positions."""
    positions = np.linspace(-10.0, 10.0, 11)
    taps = [rig.tap(Pose(x_mm=float(p * normal[0]), y_mm=float(p * normal[1]), theta_rad=0.0))
            for p in positions]
    return np.stack([t.taxels for t in taps]), positions


def test_a_line_the_model_already_explains_is_not_added_again() -> None:
    outward = np.array([1.0, 0.0])  # the circle lies on −x of the start
    with sim_rig.SimRig("circle", seed=3) as sim:
        rig = LocalRig(sim)
        model = online.OnlineModel()
        model.set_reference(rig.tap(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)).taxels)
        first = model.add_line(*_line(rig, outward))
        taxels, positions = _line(rig, outward)
    assert first.added
    revision = model.revision
    labels = model.label_line(taxels, positions, predict_within_mm=5.0)
    state = TraceState.at(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)).replace(lines_added=1)
    view = core.line_view(state, IMPROVED, positions, taxels)
    verdict = core.judge_labels(IMPROVED, view, labels.edge_mm, labels.bracketed, labels.r_mm,
                                labels.predicted_r_mm)
    assert isinstance(verdict, Explained) and abs(verdict.edge_mm - first.edge_mm) < 1.0
    assert model.revision == revision  # the dry run learnt nothing
    paper = preset("paper", taps_per_line=11)
    assert isinstance(core.judge_labels(paper, view, labels.edge_mm, labels.bracketed, labels.r_mm,
                                        labels.predicted_r_mm), AddLine)


def test_the_bootstrap_levels_tell_a_grazing_tap_from_one_on_the_edge() -> None:
    outward = np.array([1.0, 0.0])
    with sim_rig.SimRig("circle", seed=5) as sim:
        rig = LocalRig(sim)
        reference = rig.tap(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)).taxels
        line, _ = _line(rig, outward)
        on = rig.tap(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)).taxels
        off = rig.tap(Pose(x_mm=8.0, y_mm=0.0, theta_rad=0.0)).taxels  # the dome's side still touches
    state, _, reverse = core.orient(TraceState.at(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)), outward,
                                    np.linalg.norm(line, axis=1), float(np.linalg.norm(reference)))
    assert not reverse
    rule = IMPROVED.rule(TurnRecovery)
    assert isinstance(rule, TurnRecovery)

    def verdict(taxels: np.ndarray) -> object:
        return rule.on_localised(LocalisationView(state, float(np.linalg.norm(taxels)), False, False))

    assert verdict(on) is None
    assert isinstance(verdict(off), Turn)
