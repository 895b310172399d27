"""Scoring of the offline test (Table I): φ's symmetry resolved by an affine map, anomalies as the paper's."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from edgetrace.experiments.offline import TestSet, fit_phi_map, score_predictions


@dataclass
class P:
    r_mm: float
    phi: float


def _grid() -> TestSet:
    r, a = np.meshgrid(np.arange(-10.0, 11.0), [-45.0, -15.0, 15.0, 45.0])
    return TestSet(r.ravel(), a.ravel(), np.zeros((r.size, 254)))


def test_phi_map_recovers_sign_scale_and_offset() -> None:
    target = np.linspace(-2, 2, 9)
    a, b = fit_phi_map(-0.5 * target + 0.3, target)
    assert (a, b) == pytest.approx((-2.0, 0.6))
    assert fit_phi_map(np.full(4, 0.7), np.array([-1.0, 0.0, 1.0, 2.0])) == (0.0, 0.5)


def test_perfect_predictions_score_zero_whatever_phis_scale() -> None:
    tests = _grid()
    preds = [P(r, -3.0 * a / 45.0 + 1.0) for r, a in zip(tests.r_mm, tests.angle_deg, strict=True)]
    row = score_predictions(1, tests, preds, 22, 1)
    assert row.r_error_mean_mm == pytest.approx(0.0) and row.phi_error_mean == pytest.approx(0.0, abs=1e-9)
    assert (row.anomalies_r, row.anomalies_phi) == (0, 0)


def test_anomalies_are_counted_and_left_out_of_the_errors() -> None:
    tests = _grid()
    preds = [P(r + 0.5, a / 45.0 * 2.0) for r, a in zip(tests.r_mm, tests.angle_deg, strict=True)]
    preds[0] = P(30.0, 0.0)
    preds[1] = P(-13.0, 0.0)
    row = score_predictions(3, tests, preds, 64, 3)
    assert row.anomalies_r == 2
    assert row.r_error_mean_mm == pytest.approx(0.5) and row.r_error_sd_mm == pytest.approx(0.0, abs=1e-12)


def test_known_labels_keep_the_given_r_and_still_search_phi() -> None:
    from edgetrace.services.model.online import OnlineModel
    from edgetrace.services.model.synthetic import EdgeSensor

    sensor = EdgeSensor(seed=3)
    model = OnlineModel()
    model.set_reference(sensor.tap(0.0))
    r = np.linspace(-10.0, 10.0, 11)
    # labels claimed 3 mm off the truth are kept as given (no dissimilarity relabelling)
    first = model.add_labelled_line(sensor.line(r, 3.0), r)
    second = model.add_labelled_line(sensor.line(r, 0.0, angle_rad=0.5), r)
    assert first.added and second.added and first.edge_mm == 0.0
    assert np.array_equal(first.r_mm, r)
    assert model.info().n_taps == 1 + 2 * len(r)
    pred = model.predict(sensor.tap(4.0))
    assert abs(pred.r_mm - 4.0 - 3.0) < 2.0


def test_unknown_labelling_is_refused() -> None:
    from edgetrace.experiments.offline import OfflineSettings
    from edgetrace.shared.errors import ConfigError

    with pytest.raises(ConfigError, match="labels"):
        OfflineSettings(labels="guess")


def test_report_says_how_lines_were_labelled_and_reloads_table_i(tmp_path: Path) -> None:
    from edgetrace.experiments.offline import OfflineRow
    from edgetrace.experiments.paper import load_offline, write_report

    def row(seed: int) -> OfflineRow:
        return OfflineRow(lines=3, train_taps=64, test_taps=147, r_error_mean_mm=0.2 + seed,
                          r_error_sd_mm=0.1,
                          phi_error_mean=0.3, phi_error_sd=0.2, anomalies_r=seed, anomalies_phi=0,
                          labels="dissimilarity", train_angles_deg=(0.0, -30.0, 30.0))

    offline = {0: [row(0)], 1: [row(1)]}
    text = write_report(tmp_path, 2, "paper", offline, [], "edgetrace paper").read_text()
    assert "labelled by **dissimilarity**" in text and "3 line(s): 0°, -30°, 30°" in text
    assert "| 3 | 0.70" in text
    assert load_offline(tmp_path) == offline
