"""docs/protocol.md and docs/schema/*.json against the code: every key and message documented, the
generated parts regenerated (not hand-kept), and real encoded messages valid under the shipped schemas."""

from __future__ import annotations

import importlib
import inspect
import json
import shutil
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import msgspec
import msgspec.inspect as mi
import numpy as np
import pytest

from edgetrace.services.cli import main as edgetrace
from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import keys, protocol, schema
from edgetrace.shared.bench_messages import TaxelsEcho
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.messages import Array, ErrorReply, Message, decode, encode
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ExportReply,
    ImportRequest,
    LabelLineRequest,
    LabelsReply,
    LineReply,
    ModelDocument,
    ModelList,
    PredictBatchRequest,
    PredictionBatchReply,
    PredictionReply,
    PredictRequest,
    ResetReply,
    SetReferenceRequest,
    StoreProblem,
)
from edgetrace.shared.rig_messages import (
    N_TAXELS,
    ClearRequest,
    Empty,
    Frame,
    LeaseReply,
    LeaseRequest,
    MoveRequest,
    NeutralReply,
    Pose,
    PoseReply,
    ReleaseRequest,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    Truth,
    UnwindRequest,
)
from edgetrace.shared.run_events import RunEvent, TapDone
from edgetrace.shared.sim_messages import SetStimulus

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "protocol.md"
SCHEMAS = ROOT / "docs" / "schema"
MESSAGE_MODULES = ("edgetrace.shared.messages", "edgetrace.shared.rig_messages",
                   "edgetrace.shared.model_messages", "edgetrace.shared.sim_messages",
                   "edgetrace.shared.coordinator_messages", "edgetrace.shared.bench_messages",
                   "edgetrace.shared.run_events")
ERROR_MODULES = ("edgetrace.shared.errors", "edgetrace.services.pins.errors", "edgetrace.services.arm.errors",
                 "edgetrace.services.model.store", "edgetrace.services.model.objective")
SIDE_EFFECTS = {f"edgetrace/@v1/rig/{{rig}}/{k}" for k in (
    "arm/move", "arm/tap", "arm/unwind", "arm/stop", "arm/clear", "arm/lease", "arm/release",
    "tactip/neutral", "coordinator/run", "sim/stimulus")} | {
    f"edgetrace/@v1/model/{{name}}/{op}" for op in ("reset", "import", "add_line", "set_reference")}


def _builders() -> set[Any]:
    """Every public function of shared/keys.py that builds a key expression."""
    return {f for name, f in inspect.getmembers(keys, inspect.isfunction)
            if f.__module__ == "edgetrace.shared.keys" and not name.startswith(("_", "parse_", "check_"))}


def test_every_key_builder_is_described() -> None:
    described = {e.builder for e in protocol.ENDPOINTS} | set(protocol.SELECTORS)
    assert _builders() - described == set()
    assert described <= _builders()


@pytest.mark.parametrize(("builder", "ops"), [(keys.arm, keys.ArmOp), (keys.model, keys.ModelOp),
                                              (keys.coordinator, keys.CoordinatorOp)])
def test_every_operation_of_a_key_is_described_once(builder: Any, ops: Any) -> None:
    described = [e.fixed["op"] for e in protocol.ENDPOINTS if e.builder is builder]
    assert sorted(described) == sorted(op.value for op in ops)


def test_every_key_is_in_the_document_and_built_by_its_builder() -> None:
    text = DOC.read_text()
    patterns = [e.pattern() for e in protocol.ENDPOINTS]
    assert len(set(patterns)) == len(patterns)
    for e in protocol.ENDPOINTS:
        pattern = e.pattern()
        assert f"`{pattern}`" in text
        concrete = {v: protocol._sample(i) for i, v in enumerate(e.variables())}
        assert e.builder(**e.fixed, **concrete) == pattern.format(**concrete)


def test_the_side_effecting_queryables_are_those_of_the_agreed_contract() -> None:
    marked = {e.pattern() for e in protocol.ENDPOINTS if e.side_effect}
    assert marked == SIDE_EFFECTS
    assert all(e.kind == "queryable" for e in protocol.ENDPOINTS if e.side_effect)


def _defined_structs() -> set[type]:
    found = set()
    for module in map(importlib.import_module, MESSAGE_MODULES):
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, msgspec.Struct) and cls.__module__ == module.__name__ \
                    and not cls.__name__.startswith("_"):
                found.add(cls)
    return found


def test_every_message_type_is_documented_with_a_schema_file() -> None:
    documented = set(schema._all_structs())
    assert _defined_structs() - documented == {Message}  # the base, documented as Versions
    text = DOC.read_text()
    for kind in documented:
        assert f"### {kind.__name__}\n" in text
    shipped = {p.stem for p in SCHEMAS.glob("*.json")}
    assert shipped == {k.__name__ for k in protocol.message_types()}
    assert {k for k in documented if issubclass(k, Message)} - set(protocol.message_types()) == {Pose}


def test_every_array_field_has_its_shape_documented() -> None:
    for kind in schema._all_structs():
        for f in mi.type_info(kind).fields:  # type: ignore[attr-defined]
            if "Array" in schema._type(f.type):
                key = f"{kind.__name__}.{f.name}"
                assert key in schema.ARRAYS or f.name in schema.ARRAYS, key


def _codes() -> set[str]:
    """Codes of every error the services can reply with (defined in ERROR_MODULES, whatever else is
    imported: the launcher's own errors never travel), and the bus's fallback."""
    for module in ERROR_MODULES:
        importlib.import_module(module)
    found, todo = set(), [EdgetraceError]
    while todo:
        cls = todo.pop()
        if cls.__module__ in ERROR_MODULES:
            found.add(cls.code)
        todo.extend(cls.__subclasses__())
    return found | {"internal"}


def test_every_error_code_is_real_and_every_real_code_documented() -> None:
    codes = _codes()
    listed = {code for e in protocol.ENDPOINTS for code, _ in e.errors}
    assert listed <= codes
    text = DOC.read_text()
    assert {c for c in codes if f"`{c}`" not in text} == set()


def test_the_shipped_document_and_schemas_are_generated_from_the_code() -> None:
    assert schema.stale(SCHEMAS, DOC) == [], "run: edgetrace schema"


def test_a_hand_edit_or_a_code_change_is_caught(tmp_path: Path) -> None:
    out, doc = tmp_path / "schema", tmp_path / "protocol.md"
    shutil.copytree(SCHEMAS, out)
    shutil.copy(DOC, doc)
    assert schema.stale(out, doc) == []
    doc.write_text(doc.read_text().replace("| `edgetrace/@v1/models/list` | queryable",
                                           "| `edgetrace/@v1/models/all` | queryable"))
    edited = json.loads((out / "PredictRequest.json").read_text())
    edited["$defs"]["PredictRequest"]["required"] = []
    (out / "PredictRequest.json").write_text(json.dumps(edited))
    (out / "Removed.json").write_text("{}")
    problems = schema.stale(out, doc)
    named = [p.split(":")[0] for p in problems]
    assert named == [str(out / "Removed.json"), str(out / "PredictRequest.json"), str(doc)]
    assert edgetrace(["schema", "--check", "--out", str(out), "--doc", str(doc)]) == 1
    assert edgetrace(["schema", "--out", str(out), "--doc", str(doc)]) == 0
    assert edgetrace(["schema", "--check", "--out", str(out), "--doc", str(doc)]) == 0
    assert doc.read_text() == DOC.read_text() and not (out / "Removed.json").exists()


def test_a_document_without_its_generated_sections_is_refused(tmp_path: Path) -> None:
    doc = tmp_path / "protocol.md"
    doc.write_text("# protocol\n")
    assert edgetrace(["schema", "--out", str(tmp_path / "schema"), "--doc", str(doc)]) == 2
    assert doc.read_text() == "# protocol\n"


def _document() -> bytes:
    """A real model document: a reference tap and one line from the synthetic sensor."""
    sensor = EdgeSensor(noise_px=1.0, seed=3)
    model = OnlineModel(name="doc")
    model.set_reference(sensor.tap(0.0))
    positions = np.linspace(-10.0, 10.0, 11)
    model.add_line(sensor.line(positions, 1.0), positions)
    return model.to_document()


def _samples() -> list[Message]:
    """One real instance of every message of the protocol, as the services build them."""
    taxels = Array.of(np.linspace(-2.0, 2.0, N_TAXELS))
    line = Array.of(np.zeros((3, N_TAXELS)))
    pose = Pose(x_mm=1.0, y_mm=-2.5, theta_rad=0.1)
    k3 = Array.of(np.arange(3.0))
    document = _document()
    info = OnlineModel.from_document(document).info()
    return [
        MoveRequest(pose=pose), PoseReply(pose=pose, stopped=True), TapRequest(pose=pose, depth_mm=4.0),
        TapReply(tap_id=3, pose=pose, started_s=1.0, ended_s=2.0, frames=14), Empty(),
        StopRequest(reason="operator"), TapEvent(tap_id=3, phase="start", stamp_s=1.0, pose=pose),
        Frame(tap_id=3, index=0, stamp_s=1.0, image=Array.of(np.zeros((4, 5), dtype=np.uint8))),
        TaxelsRequest(timeout_s=2.0),
        TapTaxels(tap_id=3, taxels=taxels, pins_found=127, frames_used=14, peak_frame=7),
        NeutralReply(pins_found=127, stamp_s=1.0),
        Truth(name="circle", outline_mm=Array.of(np.zeros((4, 2))), height_mm=20.0,
              start_mm=Array.of(np.zeros(2))),
        SetStimulus(stimulus="circle", seed=2),
        RunRequest(stimulus="circle", settings={"step_mm": 5.0}, model="m"),
        RunReply(run_id="run-1", completed=True, reason="closed", steps=3, taps_total=40, taps_in_model=22,
                 lines_added=1, wall_s=9.5, mean_error_mm=0.2, sd_error_mm=None),
        RunStatus(running=True, run_id="run-1", step=2),
        RunProgress(run_id="run-1", step=2, taps=30, lines_added=1, phase="trace", x_mm=1.0),
        SetReferenceRequest(taxels=taxels, sigma_n=1.0), info,
        AddLineRequest(taxels=line, positions_mm=k3),
        LineReply(edge_mm=0.5, phi=0.1, bracketed=True, added=True, revision=2, n_taps=3, r_mm=k3,
                  dissimilarity=k3),
        PredictRequest(taxels=taxels),
        PredictionReply(r_mm=1.0, phi=0.0, r_sd_mm=0.1, revision=2, log_density=-3.0),
        PredictBatchRequest(taxels=line),
        PredictionBatchReply(r_mm=k3, phi=k3, r_sd_mm=k3, log_density=k3, revision=2),
        ExportReply(document=document), ImportRequest(document=document, replace=True),
        ResetReply(name="m", removed=True),
        ModelList(models=[info], problems=[StoreProblem(file="bad.gplvm", error="truncated")]),
        TaxelsEcho(taxels=taxels), ErrorReply(code="not_found", message="no model", field="name"),
        LabelLineRequest(taxels=line, positions_mm=k3, predict_within_mm=5.0),
        LabelsReply(edge_mm=0.5, bracketed=True, revision=2, r_mm=k3, dissimilarity=k3, predicted_r_mm=k3),
        UnwindRequest(turns=-1, lease_id="lease-1"), ClearRequest(lease_id="lease-1"),
        LeaseRequest(holder="edgetrace run@host pid 1", alive_key=keys.alive("run", "host-1", rig="sim")),
        LeaseReply(lease_id="lease-1", holder="edgetrace run@host pid 1"), ReleaseRequest(lease_id="lease-1"),
        decode(document, ModelDocument),
        RunEvent(run_id="run-1", seq=4, stamp_s=1.0, tap=TapDone(
            index=3, tap_id=7, phase="line", step=2, commanded=pose, reached=pose, taxels=taxels,
            pins_found=127, started_s=1.0, ended_s=2.0)),
    ]


def _validator(kind: type) -> jsonschema.protocols.Validator:
    shipped = json.loads((SCHEMAS / f"{kind.__name__}.json").read_text())
    cls = jsonschema.validators.validator_for(shipped)
    cls.check_schema(shipped)
    return cls(shipped)


def test_real_encoded_messages_are_valid_under_the_shipped_schemas() -> None:
    samples = _samples()
    assert {type(s) for s in samples} == set(protocol.message_types())
    for sample in samples:
        wire = msgpack.unpackb(encode(sample))
        _validator(type(sample)).validate(schema.to_json_form(wire))


@pytest.mark.parametrize(("kind", "doc", "why"), [
    (PredictRequest, {"v": 1}, "'taxels' is a required property"),
    (TapRequest, {"pose": {"x_mm": "far", "y_mm": 0.0}}, "'far' is not of type 'number'"),
    (TapRequest, {"pose": {"x_mm": 1.0, "y_mm": 0.0}, "depth": 3.0}, "'depth' was unexpected"),
    (Empty, {"v": 2}, "1 was expected"),
    (TapEvent, {"tap_id": 1, "phase": "middle", "stamp_s": 0.0, "pose": {"x_mm": 0.0, "y_mm": 0.0}},
     "'middle' is not one of"),
])
def test_the_schemas_refuse_what_a_sender_must_not_send(kind: type, doc: dict[str, Any], why: str) -> None:
    with pytest.raises(jsonschema.ValidationError, match=why):
        _validator(kind).validate(doc)


def test_bytes_travel_as_msgpack_bin_and_validate_as_base64() -> None:
    wire = msgpack.unpackb(encode(ExportReply(document=b"\x81\xa1v\x01")))
    assert wire["document"] == b"\x81\xa1v\x01"
    assert schema.to_json_form(wire)["document"] == "gaF2AQ=="
    _validator(ExportReply).validate(schema.to_json_form(wire))
    with pytest.raises(jsonschema.ValidationError):
        _validator(ExportReply).validate({"v": 1, "document": 5})


def test_the_empty_request_is_the_four_bytes_the_document_gives() -> None:
    assert encode(Empty()) == bytes.fromhex("81a17601")
    assert "`81 a1 76 01`" in DOC.read_text()
