"""``edgetrace robustness --reuse FILE --retrace LABELS``: an earlier benchmark's runs are read back as
they stand, only the runs named are traced afresh, the report says which is which, and a bad file or
label is refused before anything is traced."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from edgetrace.experiments import reuse
from edgetrace.experiments import robustness as rb
from edgetrace.services.cli import main as edgetrace
from edgetrace.shared.errors import ConfigError


def _earlier(tmp_path: Path, count: int = 3) -> Path:
    """A results.json of ``count`` made-up runs of the benchmark's real first draws (mean error 9.99 mm,
    which no real run here reads)."""
    results = [rb.Result(draw=d, preset="improved", completed=True, tracked=True, mean_error_mm=9.99,
                         max_error_mm=12.5, taps_in_model=50 + d.index, taps_total=400, taps_per_mm=0.5,
                         lines_added=2, wall_s=1.0, sensor="random:1", pins=127, reason="made up",
                         plot=str(tmp_path / "gone.png"), family="star", start="mid",
                         line_errors=[("bootstrap", 0.1)])
               for d in rb.draws(count, rb.PAPER_NOISE_PX)]
    rb.report(tmp_path / "earlier", results, "edgetrace robustness --draws 3")
    return tmp_path / "earlier" / "results.json"


def test_a_report_read_back_gives_the_same_runs_marked_with_where_they_came_from(tmp_path: Path) -> None:
    path = _earlier(tmp_path)
    earlier = reuse.load(path)
    assert earlier.command == "edgetrace robustness --draws 3" and len(earlier.runs) == 3
    first = earlier.runs[("d000_j1", "improved")]
    assert first.draw == rb.draws(1, rb.PAPER_NOISE_PX)[0] and first.taps_in_model == 50
    assert first.line_errors == [("bootstrap", 0.1)] and first.reused_from == str(path)
    cases = rb.draws(3, rb.PAPER_NOISE_PX)
    kept = reuse.kept(cases, ["improved"], [earlier], {"d001_j1"})
    assert sorted(kept) == [("d000_j1", "improved"), ("d002_j1", "improved")]
    text = rb.report(tmp_path / "again", list(kept.values()), "x").read_text()
    assert "Of these 2 runs, 0 were traced by this command. The other 2 were read back from" in text
    assert "(No picture: the run was read back from" in text  # the made-up plots do not exist


@pytest.mark.parametrize(("content", "said"), [
    ("{not json", "not JSON"),
    ('{"command": "x"}', "no list of runs"),
    ('{"runs": [{"preset": "improved"}]}', "runs[0] is not a run"),
    ('{"runs": [{"draw": {"index": 0}}]}', "runs[0].draw has no 'sensor_seed'"),
])
def test_a_file_that_is_not_a_results_json_is_refused_saying_what_and_where(
        tmp_path: Path, content: str, said: str) -> None:
    path = tmp_path / "results.json"
    path.write_text(content)
    with pytest.raises(ConfigError, match=re.escape(said)) as raised:
        reuse.load(path)
    assert raised.value.field == "--reuse" and str(path) in str(raised.value)


@pytest.mark.parametrize(("field", "value", "said"), [
    ("mean_error_mm", "0.5", "mean_error_mm is '0.5'"),
    ("mean_error_mm", float("nan"), "mean_error_mm is nan"),
    ("taps_in_model", True, "taps_in_model is True"),
    ("line_errors", [["bootstrap"]], "line_errors holds something other than"),
])
def test_a_run_with_a_bad_value_is_refused(tmp_path: Path, field: str, value: object, said: str) -> None:
    path = _earlier(tmp_path)
    doc = json.loads(path.read_text())
    doc["runs"][1][field] = value
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"runs\[1\]\.?.*" + re.escape(said)):
        reuse.load(path)


def test_a_run_drawn_otherwise_or_an_unknown_label_is_refused(tmp_path: Path) -> None:
    path = _earlier(tmp_path)
    doc = json.loads(path.read_text())
    doc["runs"][0]["draw"]["seed"] += 1
    path.write_text(json.dumps(doc))
    cases = rb.draws(3, rb.PAPER_NOISE_PX)
    with pytest.raises(ConfigError, match="d000_j1 improved was drawn otherwise"):
        reuse.kept(cases, ["improved"], [reuse.load(path)], set())
    assert reuse.kept(cases, ["improved"], [reuse.load(path)], {"d000_j1"})  # retraced: its seed is moot
    with pytest.raises(ConfigError, match="d007_j1 are not draws of this benchmark") as raised:
        reuse.kept(cases, ["improved"], [reuse.load(path)], {"d007_j1"})
    assert raised.value.field == "--retrace"


def test_the_command_refuses_a_bad_reuse_before_tracing_anything(tmp_path: Path) -> None:
    out = tmp_path / "out"
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    common = ["robustness", "--draws", "3", "--noisy-draws", "0", "--presets", "improved", "--out", str(out)]
    assert edgetrace([*common, "--reuse", str(bad)]) == 2
    assert edgetrace([*common, "--retrace", "d001_j1"]) == 2  # nothing to read the others from
    assert edgetrace([*common, "--reuse", str(tmp_path / "missing.json")]) == 2
    assert not out.exists()


def test_only_the_runs_named_are_traced_afresh_the_others_are_read_back(tmp_path: Path) -> None:
    earlier = _earlier(tmp_path)
    out = tmp_path / "out"
    stale = out / "runs" / "d002_j1_improved"  # an earlier run of it here must not be read back
    stale.mkdir(parents=True)
    (stale / "metrics.json").write_text("{}")
    (stale / "run.png").write_bytes(b"")
    assert edgetrace(["robustness", "--draws", "3", "--noisy-draws", "0", "--presets", "improved",
                      "--jobs", "1", "--reuse", str(earlier), "--retrace", "d002_j1", "--out", str(out)]) == 0
    runs = {r["draw"]["index"]: r for r in json.loads((out / "results.json").read_text())["runs"]}
    assert [runs[i]["mean_error_mm"] for i in (0, 1)] == [9.99, 9.99]
    assert runs[0]["reused_from"] == runs[1]["reused_from"] == str(earlier)
    traced = runs[2]
    assert traced["reused_from"] == "" and traced["completed"] and traced["mean_error_mm"] != 9.99
    assert traced["taps_in_model"] >= 22 and (stale / "run.json").exists()
    text = (out / "REPORT.md").read_text()
    assert "Of these 3 runs, 1 was traced by this command: d002_j1 improved. The other 2 were" in text


def test_several_files_join_and_the_later_one_stands_where_both_hold_a_run(tmp_path: Path) -> None:
    first = reuse.load(_earlier(tmp_path / "a", count=2))
    doc = json.loads(_earlier(tmp_path / "b", count=3).read_text())
    doc["runs"] = doc["runs"][1:]
    for run in doc["runs"]:
        run["mean_error_mm"] = 0.25
    (tmp_path / "b.json").write_text(json.dumps(doc))
    second = reuse.load(tmp_path / "b.json")
    kept = reuse.kept(rb.draws(3, rb.PAPER_NOISE_PX), ["improved"], [first, second], set())
    assert [kept[(f"d00{i}_j1", "improved")].mean_error_mm for i in range(3)] == [9.99, 0.25, 0.25]
    assert kept[("d000_j1", "improved")].reused_from == str(first.path)
    assert kept[("d001_j1", "improved")].reused_from == str(second.path)
