"""Settings, the run record (save, reload, corrupt files) and scoring."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from edgetrace.services.coordinator.presets import preset
from edgetrace.services.coordinator.record import CollectedLine, EdgeRecord, RunRecord, TapRecord
from edgetrace.services.coordinator.recorder import Recorder
from edgetrace.services.coordinator.scoring import format_table, score
from edgetrace.services.coordinator.settings import PolicySettings
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.rig_messages import Pose


def test_defaults_are_the_papers() -> None:
    s = PolicySettings()
    assert (s.step_mm, s.taps_per_line, s.line_half_width_mm, s.tolerance_mm) == (5.0, 21, 10.0, 2.0)
    assert s.tap_spacing_mm == 1.0 and s.corrections == 1
    assert s.triangle_leg_mm == 1.0 and s.turn_sensor


def test_improved_changes_only_two_constants_besides_its_rules() -> None:
    paper, better = preset("paper"), preset("improved")
    before, after = paper.settings.as_dict(), better.settings.as_dict()
    assert {k for k in before if before[k] != after[k]} == {"triangle_leg_mm", "corrections"}
    assert paper.rules == () and len(better.rules) == 12


@pytest.mark.parametrize("bad", [{"step_mm": 0.0}, {"step_mm": math.nan}, {"taps_per_line": 2},
                                 {"tap_depth_mm": 11.0}, {"max_steps": 0}, {"corrections": 0}])
def test_bad_settings_say_which(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError, match=next(iter(bad)).split("_")[0]):
        PolicySettings().replace(**bad)


def test_settings_from_env_and_back() -> None:
    env = {"EDGETRACE_POLICY_STEP_MM": "10", "EDGETRACE_POLICY_TRIANGLE_OFFSET_MM": "-2,1"}
    s = PolicySettings.from_env(env)
    assert s.step_mm == 10.0 and s.triangle_offset_mm == (-2.0, 1.0)
    assert PolicySettings.from_dict(s.as_dict()) == s
    with pytest.raises(ConfigError, match="unknown policy settings"):
        PolicySettings.from_dict({"stepmm": 3})


def _record() -> RunRecord:
    rng = np.random.default_rng(3)
    rec = RunRecord(settings=PolicySettings().as_dict(), seed=7, stimulus="circle", model="m")
    for i in range(4):
        rec.taps.append(TapRecord(index=i, tap_id=10 + i, phase="line", step=1, commanded=(i, 0.0, 0.1),
                                  reached=(i + 0.01, 0.0, 0.1), taxels=rng.normal(size=254), pins_found=127,
                                  started_s=1.0 + i, ended_s=1.5 + i, r_mm=0.5 if i else None))
    rec.lines.append(CollectedLine(step=1, phase="line", taps=[1, 2, 3], centre=(1.0, 0.0),
                                   direction=(1.0, 0.0), positions_mm=[-1.0, 0.0, 1.0], edge_mm=0.2, phi=0.0,
                                   bracketed=True, added=True, revision=2))
    rec.edges = [EdgeRecord(step=0, x_mm=53.0, y_mm=0.0, source="line"),
                 EdgeRecord(step=1, x_mm=0.0, y_mm=54.0, source="prediction")]
    rec.completed, rec.reason, rec.started_s, rec.ended_s = True, "back", 1.0, 9.0
    return rec


def test_record_round_trips_through_its_files(tmp_path) -> None:
    rec = _record()
    rec.save(tmp_path)
    back = RunRecord.load(tmp_path)
    assert back.taps_in_model == 4 and back.lines_added == 1 and back.wall_s == 8.0
    assert np.array_equal(back.taps[2].taxels, rec.taps[2].taxels)
    assert back.taps[1].reached == rec.taps[1].reached and back.taps[0].r_mm is None
    assert back.edges == rec.edges and back.lines == rec.lines and back.settings == rec.settings
    assert json.loads((tmp_path / "run.json").read_text())["taps_in_model"] == 4


def test_a_restart_sets_the_trace_so_far_apart_and_survives_the_files(tmp_path) -> None:
    rec = _record()
    rec.calibration = {"sigma_n_px": 0.7}
    Recorder(rec).restart(3, "the start is at a corner", Pose(x_mm=2.0, y_mm=14.0, theta_rad=0.3))
    assert rec.lines == [] and rec.edges == [] and rec.calibration == {} and len(rec.taps) == 4
    assert rec.start == (2.0, 14.0, 0.3) and rec.taps_in_model == 1 and rec.lines_added == 0
    (gone,) = rec.restarts
    assert gone["step"] == 3 and gone["start"] == (0.0, 0.0, 0.0) and gone["new_start"] == (2.0, 14.0, 0.3)
    assert len(gone["lines"]) == 1 and len(gone["edges"]) == 2 and gone["calibration"] == {"sigma_n_px": 0.7}
    rec.save(tmp_path)
    back = RunRecord.load(tmp_path)
    assert back.restarts[0]["reason"] == "the start is at a corner"
    assert back.restarts[0]["edges"][0]["x_mm"] == 53.0
    assert "first_read" not in gone
    Recorder(rec).restart(3, "again", Pose(x_mm=2.0, y_mm=14.5, theta_rad=0.3),
                          first_read=Pose(x_mm=2.0, y_mm=14.0, theta_rad=0.3))
    assert rec.restarts[1]["first_read"] == (2.0, 14.0, 0.3) and rec.start == (2.0, 14.5, 0.3)


def test_corrupt_records_are_refused_with_the_file_named(tmp_path) -> None:
    _record().save(tmp_path)
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"run\.json"):
        RunRecord.load(tmp_path)
    _record().save(tmp_path)
    (tmp_path / "taps.npz").write_bytes(b"garbage")
    with pytest.raises(ConfigError, match=r"taps\.npz"):
        RunRecord.load(tmp_path)
    with pytest.raises(ConfigError, match="no run record"):
        RunRecord.load(tmp_path / "missing")


def test_score_measures_distance_to_the_outline() -> None:
    a = np.linspace(0, 2 * math.pi, 3000, endpoint=False)
    outline = np.column_stack([53 * np.cos(a), 53 * np.sin(a)])
    m = score(_record(), outline)
    assert m.mean_error_mm == pytest.approx(0.5, abs=1e-3) and m.sd_error_mm == pytest.approx(0.5, abs=1e-3)
    assert (m.taps_total, m.taps_in_model, m.lines_added, m.completed) == (4, 4, 1, True)
    assert "mean_error_mm" in format_table(m)
    assert score(_record(), None).mean_error_mm is None
