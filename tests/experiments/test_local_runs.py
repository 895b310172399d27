"""The policy in process on the real simulator, pin extractor and model (no bus): it traces the circle,
and a run whose stimulus disappears ends at the step limit with its record saved."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edgetrace.experiments.local import LocalRig
from edgetrace.services.coordinator.driver import ContourFollower, Progress
from edgetrace.services.coordinator.presets import Policy, preset
from edgetrace.services.coordinator.record import CollectedLine, RunRecord
from edgetrace.services.coordinator.rig import TapSample
from edgetrace.services.coordinator.rules import FeelCheck
from edgetrace.services.coordinator.runner import write_outputs
from edgetrace.shared.rig_messages import Pose

sim_rig = pytest.importorskip("edgetrace.sim.rig")
stimuli = pytest.importorskip("edgetrace.sim.stimuli")
online = pytest.importorskip("edgetrace.services.model.online")
sensor = pytest.importorskip("edgetrace.sim.sensor")


class RemovingRig:
    """The local rig; the stimulus leaves the world after ``after`` taps (as SetStimulus "none")."""

    def __init__(self, sim: object, after: int) -> None:
        self.sim = sim
        self.local = LocalRig(sim)
        self.after = after
        self.taps = 0

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        self.taps += 1
        if self.taps == self.after:
            self.sim.load(None)  # type: ignore[attr-defined]
        return self.local.tap(pose, depth_mm)

    def unwind(self, turns: int) -> None:
        self.local.unwind(turns)


def test_traces_the_circle_anticlockwise_and_closes_the_loop(tmp_path) -> None:
    stim = stimuli.load("circle")
    policy = preset("paper", step_mm=15.0, taps_per_line=11)
    seen: list[Progress] = []
    with sim_rig.SimRig(stim, seed=1) as sim:
        record = ContourFollower(LocalRig(sim), online.OnlineModel(), policy, on_progress=seen.append).run()
    outline = np.asarray(stim.outline_mm, dtype=float)
    outcome = write_outputs(record, outline, tmp_path)
    assert record.completed, record.reason
    edges = record.edge_points()
    assert np.hypot(*edges[-1]) <= policy.settings.step_mm
    # anticlockwise: the signed area of the traced polygon is positive
    x, y = edges[:, 0], edges[:, 1]
    assert 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0
    assert outcome.metrics.mean_error_mm is not None and outcome.metrics.mean_error_mm < 1.5
    assert record.taps_in_model >= 1 + policy.settings.taps_per_line
    assert seen[-1].done and seen[-1].step == record.steps
    back = RunRecord.load(tmp_path)
    assert len(back.taps) == len(record.taps) and back.completed
    assert (tmp_path / "run.png").stat().st_size > 10_000


def test_a_run_that_loses_the_stimulus_stops_at_the_step_limit(tmp_path) -> None:
    policy = preset("paper", step_mm=10.0, taps_per_line=6, max_steps=5)
    with sim_rig.SimRig("circle", seed=2) as sim:
        rig = RemovingRig(sim, after=12)
        record = ContourFollower(rig, online.OnlineModel(), policy).run()
    write_outputs(record, None, tmp_path)
    assert not record.completed
    assert "step limit" in record.reason and record.steps == policy.settings.max_steps
    assert RunRecord.load(tmp_path).reason == record.reason


def test_the_improved_policy_keeps_free_space_lines_out_of_the_model_and_stops_when_lost(tmp_path) -> None:
    policy = preset("improved", step_mm=10.0, taps_per_line=6, max_steps=20)
    with sim_rig.SimRig("circle", seed=4) as sim:
        record = ContourFollower(RemovingRig(sim, after=12), online.OnlineModel(), policy).run()
    assert not record.completed and "lost the edge: at 4 of the last 10 steps" in record.reason
    assert record.steps < policy.settings.max_steps  # lost_edge stops it, not the step limit
    blind = [line for line in record.lines if line.contact == "none"]
    assert blind and not any(line.added or line.revision >= 0 for line in blind)
    assert all(tap.phase != "localise" or tap.r_mm is not None for tap in record.taps)


class DroppingRig:
    """The local rig, whose camera loses pins on the taps numbered in ``drop`` (1-based), as a real
    camera now and then does: those calls fail with the pins service's TooFewPins."""

    def __init__(self, sim: object, drop: set[int]) -> None:
        self.local = LocalRig(sim)
        self.drop = drop
        self.calls = 0

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        from edgetrace.services.pins.errors import TooFewPins

        self.calls += 1
        if self.calls in self.drop:
            raise TooFewPins(f"call {self.calls}: found 100 of 127 pins", field="image")
        return self.local.tap(pose, depth_mm)

    def unwind(self, turns: int) -> None:
        self.local.unwind(turns)


def test_a_tap_whose_pins_were_lost_is_taken_again_and_the_run_goes_on() -> None:
    policy = preset("paper", step_mm=10.0, taps_per_line=6, max_steps=2, tap_retries=2)
    with sim_rig.SimRig("circle", seed=2) as sim:
        rig = DroppingRig(sim, drop={3, 9, 10})
        record = ContourFollower(rig, online.OnlineModel(), policy).run()
    assert "step limit" in record.reason, record.reason
    assert rig.calls == len(record.taps) + 3  # each lost read was taken again, at the same pose
    with sim_rig.SimRig("circle", seed=2) as sim:
        rig = DroppingRig(sim, drop={3, 4, 5})
        record = ContourFollower(rig, online.OnlineModel(), policy).run()
    assert not record.completed and "TooFewPins" in record.reason and "call 5" in record.reason
    assert len(record.taps) == 2 and rig.calls == 5


def test_pooling_a_steps_taps_changes_its_edges_and_still_traces_the_circle(tmp_path) -> None:
    from edgetrace.services.coordinator import rules
    from edgetrace.services.coordinator.presets import Policy

    stim = stimuli.load("circle")
    plain = preset("improved", step_mm=15.0, taps_per_line=11)
    pooled = Policy(plain.settings, (*plain.rules, rules.PoolTaps(taps=2)), plain.preset)
    records = []
    for policy in (plain, pooled):
        with sim_rig.SimRig(stim, seed=3) as sim:
            records.append(ContourFollower(LocalRig(sim), online.OnlineModel(), policy).run())
    outline = np.asarray(stim.outline_mm, dtype=float)
    for record, where in zip(records, ("plain", "pooled"), strict=True):
        metrics = write_outputs(record, outline, tmp_path / where).metrics
        assert record.completed, record.reason
        assert metrics.mean_error_mm is not None and metrics.mean_error_mm < 1.0
    first, second = (r.edge_points() for r in records)
    n = min(len(first), len(second))
    assert not np.allclose(first[:n], second[:n])  # the driver hands the rule the step's earlier taps
    assert Policy.from_dict(pooled.as_dict()).rules[-1] == rules.PoolTaps(taps=2)


class DepthRig:
    """The local rig, noting how deep each tap was asked to press and how far its pins moved."""

    def __init__(self, sim: object) -> None:
        self.local = LocalRig(sim)
        self.depths: list[float | None] = []
        self.norms: list[float] = []
        self.poses: list[Pose] = []

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        sample = self.local.tap(pose, depth_mm)
        self.depths.append(depth_mm)
        self.poses.append(pose)
        self.norms.append(float(np.linalg.norm(sample.taxels)))
        return sample

    def unwind(self, turns: int) -> None:
        self.local.unwind(turns)


def test_a_start_felt_faintly_is_tapped_again_deeper_and_every_later_tap_presses_as_deep() -> None:
    small = sensor.PROFILES["stiff-small"]  # displacements ×0.5–0.6; at 1.5 px jitter the start reads 10 σn
    weak = dataclasses.replace(small, name="weak", noise=dataclasses.replace(small.noise, pin_jitter_px=1.5))
    improved = preset("improved", max_steps=1)
    feel = FeelCheck(deepen_below=12.0, deeper_mm=7.0)
    rules = tuple(feel if isinstance(x, FeelCheck) else x for x in improved.rules)
    policy = Policy(improved.settings, rules, improved.preset)
    with sim_rig.SimRig(stimuli.load("circle"), seed=3, sensor=weak) as sim:
        rig = DepthRig(sim)
        record = ContourFollower(rig, online.OnlineModel(), policy).run()
    assert record.calibration["tap_depth_mm"] == feel.deeper_mm
    assert "σn" in record.calibration["deepened"] and record.reason.startswith("step limit")
    first = rig.depths.index(feel.deeper_mm)
    assert set(rig.depths[:first]) == {None} and set(rig.depths[first:]) == {feel.deeper_mm}
    # the start stood first (here the usual taps read a corner and the trace started beside it): the
    # deeper reference taps are where the last usual ones were, and move the pins more
    shallow = [n for p, d, n in zip(rig.poses, rig.depths, rig.norms, strict=True)
               if p == rig.poses[first] and d is None]
    assert len(shallow) >= 3 and np.mean(rig.norms[first:first + 3]) > np.mean(shallow)
    assert len(record.restarts) <= 1  # a deeper tap is not a new start
    assert not any("σn" in x["reason"] for x in record.restarts)


def test_lines_at_later_steps_are_labelled_by_pin_energy_and_the_model_keeps_those_edges() -> None:
    from edgetrace.services.coordinator import rules as r
    from edgetrace.services.coordinator.centring import centre_by_energy

    # a tolerance no prediction meets: every step takes a line, so each later one is energy-labelled
    base = preset("improved", max_steps=3, tolerance_mm=0.01, corrections=1)
    kept = tuple(r.EnergyLabels(from_step=1) if isinstance(x, r.EnergyLabels) else x for x in base.rules
                 if not isinstance(x, (r.AdaptiveTolerance, r.SkipExplained)))
    policy = Policy(base.settings, kept, base.preset)
    model = online.OnlineModel()
    with sim_rig.SimRig(stimuli.load("circle"), seed=1) as sim:
        record = ContourFollower(LocalRig(sim), model, policy).run()
    added = [ln for ln in record.lines if ln.added]
    assert [(ln.step, ln.labels) for ln in added if ln.phase == "line"] == [
        (0, ""), (1, "energy"), (2, "energy"), (3, "energy")]  # step 0 is before from_step
    cal = record.calibration
    free, pressing = cal["free_level_px"], cal["pressing_level_px"]
    taxels = {t.index: t.taxels for t in record.taps}

    def half(line: CollectedLine) -> float | None:
        norms = np.array([np.linalg.norm(taxels[i]) for i in line.taps])
        return centre_by_energy(np.asarray(line.positions_mm), norms, free, pressing).centre_mm

    start = half(added[0])
    assert added[0].phase == "bootstrap_line" and start is not None
    for line in added:
        at = half(line)
        if line.labels == "energy":
            assert at is not None and line.edge_mm == pytest.approx(at - start, abs=1e-5)  # as recorded
    assert [ln.edge_mm for ln in model.info().lines] == [ln.edge_mm for ln in added]


def test_each_retake_of_a_line_knows_its_attempt_its_step_and_where_the_steps_lines_were_centred() -> None:
    from edgetrace.services.coordinator import rules as r
    from edgetrace.services.coordinator.actions import LineOutcome, LineView

    seen: list[tuple[str, int, int, tuple[float, ...], float]] = []

    @dataclasses.dataclass(frozen=True)
    class Spy(r.Rule):
        name = "spy"

        def on_line(self, view: LineView) -> None:
            seen.append(("view", view.state.steps, view.attempt, (), float(np.mean(view.positions_mm))))

        def after_line(self, outcome: LineOutcome, attempt: int, final: bool) -> None:
            seen.append(("outcome", outcome.step, attempt, outcome.tried_mm, outcome.centre_mm))

    # 20 mm steps, 6 mm lines and a tolerance no prediction meets: lines are retaken at several steps
    base = preset("improved", max_steps=3, step_mm=20.0, line_half_width_mm=3.0, tolerance_mm=0.01,
                  corrections=1)
    kept = tuple(x for x in base.rules
                 if not isinstance(x, (r.AdaptiveTolerance, r.SkipExplained, r.CornerStart)))  # one start
    policy = Policy(base.settings, (Spy(), *kept), base.preset)
    with sim_rig.SimRig(stimuli.load("circle"), seed=1) as sim:
        record = ContourFollower(LocalRig(sim), online.OnlineModel(), policy).run()
    lines = [ln for ln in record.lines if ln.phase in ("bootstrap_line", "line")]
    outcomes = [x for x in seen if x[0] == "outcome"]
    views = [x for x in seen if x[0] == "view"]
    assert len(outcomes) == len(views) == len(lines) and any(x[2] > 0 for x in outcomes)  # some retaken
    for k, ((_, step, attempt, tried, centre), line) in enumerate(zip(outcomes, lines, strict=True)):
        assert step == line.step and centre == pytest.approx(float(np.mean(line.positions_mm)), abs=0.3)
        earlier = lines[k - attempt:k]  # this line's loop took the ``attempt`` lines before it
        assert all(ln.step == step for ln in earlier)
        assert tried == pytest.approx([float(np.mean(ln.positions_mm)) for ln in earlier], abs=0.3)
        assert views[k][2] == attempt  # the line's view knew its attempt before the model saw it
