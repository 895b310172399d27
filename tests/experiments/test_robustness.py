"""The robustness benchmark: its draws are reproducible, its aggregates and report say what ran, and a
few real draws (random sensor × procedural shape) are traced to completion by the default preset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edgetrace.experiments import robustness as rb
from edgetrace.services.coordinator.record import CollectedLine, RunRecord
from edgetrace.sim import shapes


def _result(index: int, preset: str, *, ok: bool, error: float | None, model_taps: int,
            **start: object) -> rb.Result:
    draw = rb.Draw(index=index, sensor_seed=index, shape=f"shape:{index}", seed=index, pin_jitter_px=1.0)
    return rb.Result(draw=draw, preset=preset, completed=True, tracked=ok, mean_error_mm=error,
                     max_error_mm=None if error is None else 3 * error, taps_in_model=model_taps,
                     taps_total=4 * model_taps, taps_per_mm=0.5, lines_added=1, wall_s=1.0,
                     sensor=f"random:{index}", pins=127, reason="back within one step", plot="/none.png",
                     **start)


def test_draws_are_reproducible_and_do_not_depend_on_how_many_are_asked_for() -> None:
    few, many = rb.draws(3, 1.0), rb.draws(10, 1.0)
    assert few == many[:3] and len({d.shape for d in many}) == 10
    assert rb.draws(3, 2.0)[0] != few[0]  # another noise level, other draws
    assert rb.sensor_of(few[0]).noise.pin_jitter_px == 1.0


def test_a_draw_traced_with_several_seeds_keeps_its_sensor_and_shape_and_its_first_seed() -> None:
    once, thrice = rb.draws(2, 1.0), rb.draws(2, 1.0, seeds=3)
    assert len(thrice) == 6 and thrice[0] == once[0] and thrice[3] == once[1]
    again = thrice[:3]
    assert {(d.sensor_seed, d.shape) for d in again} == {(once[0].sensor_seed, once[0].shape)}
    assert len({d.seed for d in again}) == 3 and [d.label for d in again] == [
        "d000_j1", "d000_j1_s1", "d000_j1_s2"]
    with pytest.raises(ValueError, match="seeds must be >= 1"):
        rb.draws(2, 1.0, seeds=0)


def test_the_report_says_which_draws_the_seed_decided(tmp_path: Path) -> None:
    results = []
    for index, oks in enumerate([(True, True), (True, False), (False, False)]):
        for repeat, ok in enumerate(oks):
            r = _result(index, "improved", ok=ok, error=0.5, model_taps=22)
            r.draw = rb.Draw(index=index, sensor_seed=index, shape=f"shape:{index}", seed=10 * index + repeat,
                             pin_jitter_px=1.0, repeat=repeat)
            results.append(r)
    (outcome,) = rb.by_draw(results)
    assert (outcome.draws, outcome.every, outcome.some, outcome.none) == (3, 1, 1, 1)
    text = rb.report(tmp_path, results, "edgetrace robustness --draws 3 --seeds 2").read_text()
    assert "3 draws of (sensor, shape, seed)" in text and "2 times each with its own noise seed" in text
    assert "| improved | 1 | 3 | 1 | 1 | 1 |" in text
    assert "Does the seed decide?" not in rb.report(tmp_path, results[::2], "x").read_text()


def test_the_benchmark_refuses_fewer_than_one_seed_before_tracing_anything(tmp_path: Path) -> None:
    from edgetrace.services.cli import main as edgetrace

    assert edgetrace(["robustness", "--draws", "1", "--noisy-draws", "0", "--seeds", "0",
                      "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_a_trace_that_closes_its_loop_off_the_edge_is_a_failure() -> None:
    off = _result(0, "improved", ok=False, error=20.0, model_taps=22)
    assert off.completed and not off.ok


def test_aggregates_count_ok_runs_and_take_medians_and_tails_per_preset(tmp_path: Path) -> None:
    results = [_result(i, "improved", ok=i != 3, error=0.1 * (i + 1), model_taps=22 + 10 * i)
               for i in range(5)]
    results += [_result(i, "paper", ok=False, error=None, model_taps=400) for i in range(5)]
    improved, paper = sorted(rb.aggregate(results), key=lambda a: a.preset)
    assert (improved.runs, improved.ok, improved.max_taps_in_model) == (5, 4, 62)
    assert improved.median_mean_error_mm == pytest.approx(0.3)
    assert paper.ok == 0 and paper.median_mean_error_mm is None
    assert rb.worst(results, 2)[0].preset == "paper"
    path = rb.report(tmp_path, results, "edgetrace robustness --draws 5")
    text = path.read_text()
    assert "| improved | 1 | 5 | 4 (80 %)" in text and "edgetrace robustness --draws 5" in text
    doc = json.loads((tmp_path / "results.json").read_text())
    assert len(doc["runs"]) == 10 and doc["aggregates"][0]["runs"] == 5


def test_the_error_is_broken_down_by_kind_of_start_over_the_runs_that_stayed_on_the_edge(
        tmp_path: Path) -> None:
    tip = dict(family="star", start="vertex", restarted=False)
    results = [_result(0, "improved", ok=True, error=0.9, model_taps=22, offset_mm=0.8, **tip),
               _result(1, "improved", ok=True, error=1.1, model_taps=22, offset_mm=1.0, **tip),
               _result(2, "improved", ok=False, error=9.0, model_taps=99, offset_mm=-8.0, **tip),
               _result(3, "improved", ok=True, error=0.4, model_taps=43, offset_mm=-0.2, family="polygon",
                       start="vertex", restarted=True, start_off_mm=-0.3),
               _result(4, "improved", ok=False, error=7.0, model_taps=85, offset_mm=5.0, family="polygon",
                       start="vertex", restarted=True, start_off_mm=2.0)]
    polygon, star = rb.by_start(results)
    assert (star.family, star.start, star.runs, star.ok) == ("star", "vertex", 3, 2)
    assert star.median_mean_error_mm == pytest.approx(1.0) and star.median_offset_mm == pytest.approx(0.9)
    assert star.median_abs_start_off_mm is None  # never started again
    assert polygon.restarted and polygon.median_offset_mm == pytest.approx(-0.2)  # over the OK run only
    assert polygon.median_abs_offset_mm == pytest.approx(0.2)
    assert polygon.median_abs_start_off_mm == pytest.approx(1.15)  # over both restarts, OK or not
    text = rb.report(tmp_path, results, "edgetrace robustness --draws 5").read_text()
    assert "| improved | 1 | star | vertex | no | 3 | 2 | 1.00 | +0.90 | 0.90 | — |" in text
    assert "| improved | 1 | polygon | vertex | yes | 2 | 1 | 0.40 | -0.20 | 0.20 | 1.15 |" in text


def _line(phase: str, edge_mm: float, *, bracketed: bool = True, added: bool = False) -> CollectedLine:
    """A line along +x through (10, 0): its edge is at x = 10 + edge_mm."""
    return CollectedLine(step=1, phase=phase, taps=[0], centre=(10.0, 0.0), direction=(1.0, 0.0),
                         positions_mm=[-1.0, 1.0], edge_mm=edge_mm, phi=0.0, bracketed=bracketed, added=added,
                         revision=-1)


def test_each_line_that_crossed_the_edge_is_scored_against_the_outline_by_kind(tmp_path: Path) -> None:
    square = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]])  # edge at x = 10
    record = RunRecord(settings={}, lines=[
        _line("bootstrap_line", 0.2, added=True), _line("line", -1.5, added=True), _line("line", 3.0),
        _line("line", 9.0, bracketed=False), _line("recentre", 0.5)])
    errors = rb.line_errors(record, square)
    assert [k for k, _ in errors] == ["bootstrap", "added", "explained"]  # not the uncrossed, the corner's
    assert np.allclose([e for _, e in errors], [0.2, -1.5, 3.0])
    results = [_result(i, "improved", ok=True, error=0.5, model_taps=22, line_errors=errors)
               for i in range(2)]
    explained = next(a for a in rb.line_accuracy(results) if a.kind == "explained")
    assert (explained.lines, explained.median_abs_error_mm, explained.over_2mm) == (2, 3.0, 2)
    text = rb.report(tmp_path, results, "edgetrace robustness --draws 2").read_text()
    assert "| improved | 1 | added | 2 | 1.50 | 1.50 | 0 |" in text


@pytest.mark.parametrize("index", [3])
def test_a_random_sensor_on_a_procedural_shape_is_traced_round(index: int, tmp_path: Path) -> None:
    draw = rb.draws(index + 1, rb.PAPER_NOISE_PX)[index]
    result = rb.run_one((draw, "improved", str(tmp_path)))
    assert result.ok, result.reason
    assert result.taps_in_model <= 106 and result.mean_error_mm is not None


def test_a_polygon_started_on_its_sharpest_vertex_starts_again_beside_it_and_is_traced_round(
        tmp_path: Path) -> None:
    draw = rb.draws(28, rb.PAPER_NOISE_PX)[27]  # a vertex whose reference covered 0.36, on a 127-pin tip
    assert shapes.load(draw.shape).info["start"] == "vertex"
    result = rb.run_one((draw, "improved", str(tmp_path)))
    record = RunRecord.load(tmp_path / "runs" / f"{draw.label}_improved")
    assert len(record.restarts) == 1 and "corner" in record.restarts[0]["reason"]
    assert result.restarted and result.offset_mm is not None and abs(result.offset_mm) < 1.0
    assert result.start_off_mm is not None and abs(result.start_off_mm) < 0.5
    assert result.ok, result.reason
    assert result.mean_error_mm is not None and result.mean_error_mm < 1.0  # 1.94 mm with 3 lines to 17 mm
