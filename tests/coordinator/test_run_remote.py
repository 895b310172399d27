"""``edgetrace run`` against a running stack (real router, model, sim, pins and coordinator processes):
the record comes back to ``--out``, the default model is named per rig and stimulus, a second run on it
is refused before any tap unless ``--fresh``, the service's EDGETRACE_POLICY_* apply under the flags, and
output folders outside the service's results root are refused before work."""

from __future__ import annotations

import json
import threading

import pytest

from edgetrace.services import cli
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.model.client import ModelClient
from edgetrace.shared import connect as shared_connect
from edgetrace.shared import keys
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.rig_messages import Empty

pytestmark = pytest.mark.integration

RUN = ["run", "--stimulus", "circle", "--step", "20", "--taps-per-line", "6", "--seed", "4", "--no-progress"]


@pytest.fixture
def stack(router, tmp_path):
    """The services of a sim stack on the test's router; the coordinator's results root and its policy
    variable (at most 2 steps) are the test's."""
    router.spawn("edgetrace.services.model", wait_for="model",
                 EDGETRACE_MODEL_STORE_DIR=str(tmp_path / "models"))
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins")
    router.spawn("edgetrace.services.coordinator", wait_for="coordinator",
                 EDGETRACE_COORDINATOR_OUT_ROOT=str(tmp_path / "runs"), EDGETRACE_POLICY_MAX_STEPS="2")
    return router


def test_named_models_are_kept_refused_and_started_afresh_only_when_told(stack, bus, tmp_path, capsys,
                                                                         monkeypatch) -> None:
    connect = ["--connect", stack.endpoint]
    code = cli.main([*RUN, *connect, "--out", str(tmp_path / "a")])
    printed = capsys.readouterr().out
    first = RunRecord.load(tmp_path / "a")
    assert code in (0, 1) and first.model == "sim-circle" and "edgetrace model info sim-circle" in printed
    assert first.settings["max_steps"] == 2  # the service's EDGETRACE_POLICY_MAX_STEPS
    assert {p.name for p in (tmp_path / "a").iterdir()} == {"run.json", "taps.npz", "metrics.json", "run.png",
                                                           "run.mcap"}  # the run, recorded by default
    model = ModelClient(bus, "sim-circle")
    before = model.info()
    assert before.n_taps == first.taps_in_model

    code = cli.main([*RUN, *connect, "--out", str(tmp_path / "b")])
    said = capsys.readouterr().err.strip()
    assert code == 2 and said.startswith("edgetrace run: model 'sim-circle' already exists"), said
    assert said.endswith("pass --fresh to start it afresh, or --model NAME to train another")
    assert not (tmp_path / "b").exists() and len(list((tmp_path / "runs").iterdir())) == 1
    assert model.info() == before  # refused before any tap: the model is untouched

    code = cli.main([*RUN, *connect, "--fresh", "--max-steps", "1", "--out", str(tmp_path / "c")])
    again = RunRecord.load(tmp_path / "c")
    assert code in (0, 1) and again.settings["max_steps"] == 1  # the flag wins over the service's variable
    after = model.info()
    assert after.created_s > before.created_s and after.n_taps == again.taps_in_model

    for var in ("EDGETRACE_ZENOH_CONNECT", "EDGETRACE_ZENOH_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(shared_connect, "DEFAULT_ENDPOINT", stack.endpoint)  # as if it were :7447
    code = cli.main([*RUN, "--model", "second", "--out", str(tmp_path / "d")])
    assert f"using the stack at {stack.endpoint}" in capsys.readouterr().err  # no --connect: the default
    assert code in (0, 1) and RunRecord.load(tmp_path / "d").model == "second"
    assert model.info() == after  # a run trains only the model it names
    assert sorted(m.name for m in ModelClient.list(bus).models) == ["second", "sim-circle"]

    shape = tmp_path / "line.json"
    shape.write_text(json.dumps({"name": "line", "outline_mm": [[0, 0], [10, 0]]}))
    code = cli.main(["run", "--stimulus-file", str(shape), "--out", str(tmp_path / "e"), "--no-progress"])
    said = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and said[-1].startswith("edgetrace run: outline_mm: ")
    assert "3 distinct points" in said[-1]
    assert len(said) == 2 and not (tmp_path / "e").exists()  # the line above: "using the stack at …"
    assert sorted(m.name for m in ModelClient.list(bus).models) == ["second", "sim-circle"]  # no sim-line


def test_an_output_folder_outside_the_results_root_is_refused_before_work(stack, bus, tmp_path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    (tmp_path / "runs").mkdir(exist_ok=True)
    (tmp_path / "runs" / "escape").symlink_to(outside)
    run = keys.coordinator("sim", "run")
    with pytest.raises(RemoteError, match="out_dir must be a relative folder") as caught:
        bus.request(run, _Raw(out_dir="../../x"), RunReply, timeout_s=30.0)
    assert caught.value.code == "bad_message"
    with pytest.raises(RemoteError, match="not a folder below the results root") as caught:
        bus.request(run, RunRequest(stimulus="circle", out_dir="escape/run"), RunReply, timeout_s=30.0)
    assert caught.value.code == "bad_config" and caught.value.field == "out_dir"
    assert list(outside.iterdir()) == [] and not ModelClient.list(bus).models
    status = bus.request(keys.coordinator("sim", "status"), Empty(), RunStatus)
    assert not status.running and status.step == 0 and status.taps == 0
    assert status.last_reason.startswith("failed: 'escape/run' is not a folder below the results root")


class _Raw(RunRequest, kw_only=True):
    """A RunRequest whose own checks are skipped, as a foreign client could send it."""

    def __post_init__(self) -> None:
        pass


def test_a_run_naming_no_stimulus_runs_on_the_rig_as_it_is(router, bus, tmp_path, capsys) -> None:
    """``--rig NAME`` without a stimulus: nothing is loaded (a real rig's object; here the sim's own),
    and the model is ``{rig}-run``."""
    rig = {"EDGETRACE_RIG": "bench"}
    router.spawn("edgetrace.services.model", wait_for="model",
                 EDGETRACE_MODEL_STORE_DIR=str(tmp_path / "models"))
    router.spawn("edgetrace.sim", wait_for="sim", EDGETRACE_SIM_STIMULUS="flower", **rig)
    router.spawn("edgetrace.services.pins", wait_for="pins", **rig)
    router.spawn("edgetrace.services.coordinator", wait_for="coordinator",
                 EDGETRACE_COORDINATOR_OUT_ROOT=str(tmp_path / "runs"), **rig)
    argv = ["run", "--rig", "bench", "--step", "20", "--taps-per-line", "6", "--max-steps", "1",
            "--connect", router.endpoint, "--out", str(tmp_path / "out")]
    code = cli.main(argv)
    record = RunRecord.load(tmp_path / "out")
    shown = capsys.readouterr().err
    assert code in (0, 1), shown
    assert "tracing" in shown and "phase=" in shown and f"taps={len(record.taps)}" in shown  # progress bar
    assert record.rig == "bench" and record.model == "bench-run" and record.stimulus == "flower"
    assert ModelClient(bus, "bench-run").info().n_taps == record.taps_in_model
    code = cli.main(["run", "--rig", "sim", "--connect", router.endpoint, "--out", str(tmp_path / "other")])
    said = capsys.readouterr().err
    assert code == 2 and "no coordinator service serves rig 'sim'" in said and "--rig" in said, said


def test_a_coordinator_that_dies_mid_run_is_reported_at_once(stack, bus, tmp_path, capsys) -> None:
    coordinator = stack.children[-1]
    tracing = threading.Event()
    bus.subscribe(keys.coordinator("sim", "progress"), RunProgress,
                  lambda _key, msg: tracing.set() if msg.taps >= 3 else None)
    killer = threading.Thread(target=lambda: tracing.wait(120.0) and coordinator.kill(), daemon=True)
    killer.start()
    code = cli.main([*RUN, "--max-steps", "50", "--connect", stack.endpoint, "--out", str(tmp_path / "x")])
    said = capsys.readouterr().err
    assert tracing.is_set() and code == 2, said
    assert "the coordinator service of rig 'sim' went away during the run" in said
    assert not (tmp_path / "x").exists()
