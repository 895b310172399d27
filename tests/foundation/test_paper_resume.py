"""``edgetrace paper`` is resumable: a run is kept once its record, metrics and plot are written; a paper
killed midway keeps the finished runs, ``--report-only`` then names what is missing, and the same command
again does only the rest."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgetrace.experiments.paper import CONFIGS, saved_result, saved_results

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
assert Path(sys.modules[saved_result.__module__].__file__ or "").is_relative_to(ROOT), "tests this checkout"
CONFIG = next(c for c in CONFIGS if c.label == "circle_step20_taps21")
PAPER = [sys.executable, "-m", "edgetrace.services.cli", "paper", "--seeds", "2", "--only", "circle_step20",
         "--skip-offline", "--jobs", "1", "--preset", "improved"]


def _until(condition, proc: subprocess.Popen[str], timeout_s: float = 400.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert proc.poll() is None, "the paper run ended before the condition held"
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.2)


def test_an_interrupted_paper_keeps_its_finished_runs_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    cmd = [*PAPER, "--out", str(out)]
    first = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _until(lambda: saved_result(out, CONFIG, 0, "improved") is not None, first)
    finally:
        first.send_signal(signal.SIGKILL)
        _, err = first.communicate(timeout=30)
    assert "circle_step20_taps21 seed 0: " in err, "each run's result is shown as it finishes"
    assert saved_result(out, CONFIG, 1, "improved") is None, "seed 1 was cut short: it is still to do"
    kept = (out / "runs" / "circle_step20_taps21_seed0" / "metrics.json").stat().st_mtime_ns

    report = subprocess.run([*cmd, "--report-only"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    note = "Incomplete: 1 of 2 runs have no finished record yet** (circle_step20_taps21 seed 1)"
    assert note in report.stdout
    assert "the report is incomplete: 1 of 2 runs" in report.stderr
    assert json.loads((out / "results.json").read_text())["missing"] == ["circle_step20_taps21 seed 1"]

    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert "resuming: 1 of 2 runs already finished" in again.stderr, again.stderr
    assert "circle_step20_taps21 seed 1: " in again.stderr and "seed 0: " not in again.stderr
    assert (out / "runs" / "circle_step20_taps21_seed0" / "metrics.json").stat().st_mtime_ns == kept
    assert set(saved_results(out, 2, "improved", [CONFIG])) == {(CONFIG.label, 0), (CONFIG.label, 1)}
    assert "Incomplete" not in (out / "REPORT.md").read_text()
    assert json.loads((out / "results.json").read_text())["missing"] == []
    assert saved_results(out, 2, "paper", [CONFIG]) == {}, "runs made with another preset are not reused"


def test_report_only_on_an_empty_folder_names_every_run_missing(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    done = subprocess.run([*PAPER, "--out", str(out), "--report-only"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "Incomplete: 2 of 2 runs" in (out / "REPORT.md").read_text()


def test_a_plot_cut_short_means_the_run_is_redone(tmp_path: Path) -> None:
    folder = tmp_path / "runs" / f"{CONFIG.label}_seed0"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text("{}")
    (folder / "run.json").write_text(json.dumps({"seed": 0, "settings": {}}))
    (folder / "run.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    assert saved_result(tmp_path, CONFIG, 0, "improved") is None
