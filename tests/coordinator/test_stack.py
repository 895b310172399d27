"""End to end through real processes: ``edgetrace run`` on a local sim stack of its own, and the
coordinator service driven over the bus while the stimulus is taken away mid-run."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from edgetrace.services import cli
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.shared import keys
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.rig_messages import Empty, Truth
from edgetrace.shared.sim_messages import SetStimulus

pytestmark = pytest.mark.integration


def test_edgetrace_run_starts_the_local_stack_and_traces_the_circle(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.delenv("EDGETRACE_ZENOH_CONNECT", raising=False)
    monkeypatch.delenv("EDGETRACE_ZENOH_CONFIG", raising=False)
    out, volumes = tmp_path / "run", tmp_path / "volumes"
    code = cli.main(["run", "--stimulus", "circle", "--step", "15", "--taps-per-line", "11", "--seed", "1",
                     "--local", "--data", str(volumes), "--out", str(out), "--no-progress"])
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 0, metrics["reason"]
    for key in ("completed", "mean_error_mm", "sd_error_mm", "taps_total", "taps_in_model", "lines_added",
                "steps", "wall_s"):
        assert key in metrics
    assert metrics["completed"] and metrics["mean_error_mm"] < 1.5
    assert (out / "run.png").exists() and "run.png" in printed and "mean_error_mm" in printed
    assert len(RunRecord.load(out).taps) == metrics["taps_total"]
    assert "edgetrace model info sim-circle" in printed and RunRecord.load(out).model == "sim-circle"
    assert [p.name for p in (volumes / "models").glob("sim-circle.gplvm")] == ["sim-circle.gplvm"]
    kept = list((volumes / "results").iterdir())  # the service keeps its own copy of the record
    assert len(kept) == 1 and (kept[0] / "run.json").read_bytes() == (out / "run.json").read_bytes()


def test_the_service_runs_a_request_and_a_lost_stimulus_ends_at_the_step_limit(router, bus, tmp_path) -> None:
    env = {"EDGETRACE_MODEL_STORE_DIR": str(tmp_path / "models")}
    router.spawn("edgetrace.services.model", wait_for="model", **env)
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins")
    router.spawn("edgetrace.services.coordinator", wait_for="coordinator",
                 EDGETRACE_COORDINATOR_OUT_ROOT=str(tmp_path / "runs"))
    progress: list[RunProgress] = []
    removed = threading.Event()

    def on_progress(_key: str, msg: RunProgress) -> None:
        progress.append(msg)
        if msg.step >= 2 and not removed.is_set():
            removed.set()
            threading.Thread(target=_remove_stimulus, args=(router.config,), daemon=True).start()

    bus.subscribe(keys.coordinator("sim", "progress"), RunProgress, on_progress)
    settings = {"step_mm": 10.0, "taps_per_line": 6, "max_steps": 6}
    request = RunRequest(stimulus="circle", seed=3, settings=settings)
    reply = bus.request(keys.coordinator("sim", "run"), request, RunReply, timeout_s=300.0)
    assert removed.is_set() and not reply.completed
    assert "step limit" in reply.reason and reply.steps == 6
    record = RunRecord.load(reply.record_dir)
    assert record.reason == reply.reason and len(record.taps) == reply.taps_total
    assert reply.model == record.model == "sim-circle" and not reply.files  # files only when asked
    assert Path(reply.record_dir).parent == (tmp_path / "runs").resolve()
    assert progress[-1].done and progress[-1].reason == reply.reason
    status = bus.request(keys.coordinator("sim", "status"), Empty(), RunStatus)
    assert not status.running and status.last_reason == reply.reason
    with pytest.raises(RemoteError, match="unknown policy settings"):
        bus.request(keys.coordinator("sim", "run"), RunRequest(settings={"stepmm": 3}), RunReply,
                    timeout_s=30.0)


def _remove_stimulus(config: object) -> None:
    from edgetrace.shared.bus import Bus

    with Bus(config) as b:  # type: ignore[arg-type]
        b.request(keys.sim_stimulus("sim"), SetStimulus(stimulus="none"), Truth, timeout_s=30.0)


def test_a_second_run_on_a_leased_rig_is_refused_at_once_naming_the_holder(
        router, bus, tmp_path, monkeypatch, capsys) -> None:
    env = {"EDGETRACE_MODEL_STORE_DIR": str(tmp_path / "models")}
    router.spawn("edgetrace.services.model", wait_for="model", **env)
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins")
    router.spawn("edgetrace.services.coordinator", wait_for="coordinator",
                 EDGETRACE_COORDINATOR_OUT_ROOT=str(tmp_path / "runs"))
    tracing = threading.Event()
    bus.subscribe(keys.coordinator("sim", "progress"), RunProgress,
                  lambda _key, msg: tracing.set() if msg.step >= 1 else None)
    replies: list[RunReply] = []
    first = threading.Thread(target=lambda: replies.append(bus.request(
        keys.coordinator("sim", "run"), RunRequest(stimulus="circle", seed=2,
                                                   settings={"step_mm": 20.0, "taps_per_line": 6}),
        RunReply, timeout_s=300.0)))
    first.start()
    assert tracing.wait(120.0), "the coordinator's run never reported a step"
    monkeypatch.setenv("EDGETRACE_ZENOH_CONNECT", router.endpoint)
    code = cli.main(["run", "--stimulus", "flower", "--out", str(tmp_path / "second"), "--no-progress"])
    said = capsys.readouterr().err
    first.join(300.0)
    assert code == 2 and "a run is already going on rig sim" in said, said
    assert not (tmp_path / "second").exists()
    assert replies and replies[0].completed, replies  # the first run never saw the second
