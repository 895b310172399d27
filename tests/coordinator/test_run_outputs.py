"""What a run decides before its first tap, and what it writes: model names, run ids, output folders
confined to their root, policy variables, and the plot's title."""

from __future__ import annotations

import os
from pathlib import Path

import msgspec
import numpy as np
import pytest

from edgetrace.services.coordinator.checks import confined, policy_env, prepare_out_dir
from edgetrace.services.coordinator.plot import display_name, run_title
from edgetrace.services.coordinator.record import EdgeRecord, RunRecord
from edgetrace.services.coordinator.runner import default_model_name, run_id
from edgetrace.services.coordinator.scoring import score
from edgetrace.services.coordinator.service import CoordinatorSettings
from edgetrace.shared.coordinator_messages import RunReply, RunRequest
from edgetrace.shared.errors import ConfigError, InvalidName, MessageError
from edgetrace.shared.messages import decode, encode


@pytest.mark.parametrize(("rig", "stimulus", "stimulus_json", "name"), [
    ("sim", "circle", None, "sim-circle"),
    ("irb120", None, None, "irb120-run"),
    ("sim", None, '{"name": "peanut", "outline_mm": []}', "sim-peanut"),
    ("sim", None, "not json", "sim-custom"),
])
def test_the_default_model_is_one_per_rig_and_stimulus(rig: str, stimulus: str | None,
                                                      stimulus_json: str | None, name: str) -> None:
    assert default_model_name(rig, stimulus, stimulus_json) == name


def test_run_ids_are_unique_even_within_one_microsecond() -> None:
    ids = [run_id() for _ in range(2000)]
    assert len(set(ids)) == len(ids)
    assert all(i.startswith("run-") and str(os.getpid()) in i for i in ids)


def test_an_output_folder_is_confined_to_the_results_root(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    root.mkdir()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (root / "link").symlink_to(outside)
    assert confined(root, "a/b") == (root / "a" / "b").resolve()
    for bad in ("../x", "a/../../x", "link/run", str(outside), "."):
        with pytest.raises(ConfigError, match="not a folder below the results root") as caught:
            confined(root, bad)
        assert caught.value.field == "out_dir"
    assert sorted(p.name for p in root.iterdir()) == ["link"]  # nothing created


@pytest.mark.parametrize("out_dir", ["../x", "/etc", "a/../..", "", "a\\..\\b"])
def test_a_request_naming_a_folder_outside_its_root_does_not_decode(out_dir: str) -> None:
    with pytest.raises(ValueError, match="out_dir must be a relative folder"):
        RunRequest(out_dir=out_dir)
    with pytest.raises(MessageError, match="out_dir must be a relative folder"):
        decode(msgspec.msgpack.encode({"v": 1, "out_dir": out_dir}), RunRequest)


def test_an_output_folder_is_checked_without_creating_it(tmp_path: Path) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert prepare_out_dir(tmp_path / "new" / "deep") == tmp_path / "new" / "deep"
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        prepare_out_dir(a_file)
    with pytest.raises(ConfigError, match="is not a folder"):
        prepare_out_dir(a_file / "sub")


def test_policy_variables_are_read_checked_and_named() -> None:
    env = {"EDGETRACE_POLICY_STEP_MM": "7.5", "EDGETRACE_POLICY_TAPS_PER_LINE": "11", "OTHER": "x"}
    assert policy_env(env) == {"step_mm": 7.5, "taps_per_line": 11}
    assert policy_env({}) == {}
    with pytest.raises(ConfigError, match="EDGETRACE_POLICY_STEP_MM must be a float; got 'abc'"):
        policy_env({"EDGETRACE_POLICY_STEP_MM": "abc"})
    with pytest.raises(ConfigError, match=r"unknown policy variable.*EDGETRACE_POLICY_STEPMM"):
        policy_env({"EDGETRACE_POLICY_STEPMM": "3"})


def test_a_bad_default_model_name_stops_the_service_settings() -> None:
    assert CoordinatorSettings().model == ""
    with pytest.raises(InvalidName, match="EDGETRACE_COORDINATOR_MODEL"):
        CoordinatorSettings(model="a/b")


def test_the_reply_carries_only_record_files() -> None:
    reply = RunReply(run_id="r", completed=True, reason="", steps=1, taps_total=1, taps_in_model=1,
                     lines_added=0, wall_s=1.0, files={"run.json": b"{}"})
    assert decode(encode(reply), RunReply).files == {"run.json": b"{}"}
    with pytest.raises(ValueError, match="files must be among"):
        RunReply(run_id="r", completed=True, reason="", steps=1, taps_total=1, taps_in_model=1,
                 lines_added=0, wall_s=1.0, files={"../../etc/passwd": b""})


def test_the_plot_title_says_the_stimulus_tracked_and_the_error() -> None:
    record = RunRecord(settings={"step_mm": 5.0}, stimulus="foam_brick", completed=True)
    record.edges = [EdgeRecord(step=1, x_mm=0.0, y_mm=0.5, source="line")]
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    title = run_title(record, score(record, square))
    assert title == "foam brick · step 5.0 mm · completed, tracked · mean error 0.50 mm · 0 lines"
    unscored = run_title(record, score(record, None))
    assert unscored == "foam brick · step 5.0 mm · completed · 0 lines"
    assert display_name(None) == "unknown stimulus"
