"""The demo run's recording shipped in docs/recordings/ is small enough, self-sufficient (the plot and the
metrics come back from it alone) and replays (docs/recordings/README.md says how it was made)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edgetrace.services.coordinator.scoring import score
from edgetrace.services.observe.recording import read
from edgetrace.services.observe.redraw import plot_recording
from edgetrace.services.observe.replay import replay

DEMO = Path(__file__).resolve().parents[2] / "docs" / "recordings" / "demo.mcap"


@pytest.fixture(scope="module")
def demo():
    return read(DEMO)


def test_the_demo_recording_is_under_2_mb_and_holds_a_whole_run(demo) -> None:
    assert DEMO.stat().st_size < 2_000_000
    assert demo.start.stimulus == "circle" and demo.settings["step_mm"] == 5.0
    assert demo.end is not None and demo.end.completed
    assert len(demo.taps) == demo.end.taps_total and len(demo.frames) >= 2
    assert all(len(frames) == 14 for frames in demo.frames.values())


def test_the_plot_and_the_metrics_come_back_from_the_recording_alone(demo, tmp_path: Path) -> None:
    png = plot_recording(DEMO, tmp_path / "demo.png")
    assert png.stat().st_size > 10_000
    record, outline = demo.to_record(), demo.outline_mm()
    assert outline is not None
    metrics = score(record, outline)
    assert demo.end is not None
    assert metrics.taps_total == demo.end.taps_total and metrics.lines_added == demo.end.lines_added
    assert metrics.mean_error_mm == pytest.approx(demo.end.mean_error_mm, abs=1e-9)


def test_the_demo_replays_from_its_jpeg_frames_close_to_the_run(demo) -> None:
    result = replay(demo)
    assert result.reextracted == len(demo.frames) and not result.failed
    assert max(result.taxel_diff_px) < 0.5
    assert result.lines_added == demo.end.lines_added
    assert np.max(np.abs(result.r_diff_mm)) < 0.1
