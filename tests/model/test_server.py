"""ModelServer in process: persistence before the reply, restart answers identically, bad input and bad
files refused with nothing changed."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest

from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.server import ModelServer
from edgetrace.services.model.settings import ModelSettings
from edgetrace.shared.errors import Conflict, EdgetraceError, MessageError, NotFound
from edgetrace.shared.messages import Array, decode, encode
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ImportRequest,
    LabelLineRequest,
    PredictBatchRequest,
    PredictRequest,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import Empty

from .helpers import POSITIONS, lines, probes, sensor


def _server(folder: Path) -> ModelServer:
    return ModelServer(ModelSettings(store_dir=str(folder)))


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    server = _server(tmp_path)
    s = sensor()
    server.set_reference("a", SetReferenceRequest(taxels=Array.of(s.tap(0.0))))
    for line in lines(s):
        server.add_line("a", AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS)))
    server.set_reference("b", SetReferenceRequest(taxels=Array.of(s.tap(0.5)), sigma_n=1.5))
    return tmp_path


def _batch(server: ModelServer, name: str) -> tuple[int, bytes]:
    taxels, _ = probes(sensor(seed=99))
    reply = server.predict_batch(name, PredictBatchRequest(taxels=Array.of(taxels)))
    return reply.revision, encode(reply)


def test_a_line_sent_with_its_edge_is_labelled_there_and_kept_so_across_a_restart(folder: Path) -> None:
    server = _server(folder)
    line = sensor(seed=31).line(POSITIONS, 0.7)
    reply = server.add_line("b", AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS),
                                                edge_mm=-1.25))
    assert reply.added and reply.edge_mm == -1.25 and np.allclose(reply.r_mm.numpy(), POSITIONS + 1.25)
    assert [ln.edge_mm for ln in _server(folder).info("b", Empty()).lines] == [-1.25]
    with pytest.raises(ValueError, match="edge_mm"):
        AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS), edge_mm=float("nan"))


def test_every_change_is_on_disk_and_a_restart_answers_identically(folder: Path) -> None:
    first = _server(folder)
    again = _server(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["a.gplvm", "b.gplvm"]
    assert encode(first.list(Empty())) == encode(again.list(Empty()))
    assert first.info("a", Empty()).revision == 3
    assert _batch(first, "a") == _batch(again, "a")
    assert again.info("b", Empty()).sigma_n == 1.5


def _raw(**fields: object) -> bytes:
    """A request as msgpack without the constructor's checks (what a careless client could send)."""
    return msgspec.msgpack.encode({"v": 1, **fields})


def _line(taxels: np.ndarray, positions: np.ndarray) -> bytes:
    return _raw(taxels=Array.of(taxels), positions_mm=Array.of(positions))


def _bad_requests() -> dict[str, tuple[str, str, bytes, type]]:
    ok = Array.of(np.zeros(254))
    nan = np.zeros(254)
    nan[3] = np.nan
    z3 = np.zeros((3, 254))
    return {
        "wrong dimensions": ("a", "predict", _raw(taxels=Array.of(np.zeros(250))), PredictRequest),
        "batch of wrong width": ("a", "predict_batch", _raw(taxels=Array.of(np.zeros((2, 3)))),
                                 PredictBatchRequest),
        "NaN": ("a", "predict", _raw(taxels=Array.of(nan)), PredictRequest),
        "line of inf": ("a", "add_line", _line(np.full((3, 254), np.inf), POSITIONS[:3]), AddLineRequest),
        "not msgpack": ("a", "predict", b"\xc1\xc1", PredictRequest),
        "empty line": ("a", "add_line", _line(np.zeros((0, 254)), np.zeros(0)), AddLineRequest),
        "1-tap line": ("a", "add_line", _line(np.zeros((1, 254)), np.zeros(1)), AddLineRequest),
        "positions not increasing": ("a", "add_line", _line(z3, np.array([2.0, 1.0, 0.0])), AddLineRequest),
        "unknown model": ("nobody", "predict", _raw(taxels=ok), PredictRequest),
        "predict before a line": ("b", "predict", _raw(taxels=ok), PredictRequest),
        "add_line before a reference": ("nobody", "add_line", _line(z3, POSITIONS[:3]), AddLineRequest),
        "reference twice": ("a", "set_reference", _raw(taxels=ok), SetReferenceRequest),
        "truncated import": ("a", "import_", _raw(document=b"\x8e\xa6format", replace=True), ImportRequest),
        "tap of another tip": ("a", "predict", _raw(taxels=Array.of(np.zeros(662))), PredictRequest),
        "line of another tip": ("a", "add_line", _line(np.zeros((3, 200)), POSITIONS[:3]), AddLineRequest),
        "label a line of another tip": ("b", "label_line", _line(np.zeros((3, 200)), POSITIONS[:3]),
                                        LabelLineRequest),
        "label a line of odd width": ("a", "label_line", _line(np.zeros((3, 253)), POSITIONS[:3]),
                                      LabelLineRequest),
        "label a line before a reference": ("nobody", "label_line", _line(z3, POSITIONS[:3]),
                                            LabelLineRequest),
        "label with a negative distance": ("a", "label_line", _raw(
            taxels=Array.of(z3), positions_mm=Array.of(POSITIONS[:3]), predict_within_mm=-1.0),
            LabelLineRequest),
        "label with positions not increasing": ("a", "label_line", _line(z3, np.array([2.0, 1.0, 0.0])),
                                                LabelLineRequest),
    }


@pytest.mark.parametrize("case", sorted(_bad_requests()))
def test_bad_requests_get_a_clear_error_and_change_nothing(case: str, folder: Path) -> None:
    name, op, payload, kind = _bad_requests()[case]
    server = _server(folder)
    files = {p.name: p.read_bytes() for p in folder.iterdir()}
    revisions = {m.name: m.revision for m in server.list(Empty()).models}
    with pytest.raises(EdgetraceError) as err:
        getattr(server, op)(name, decode(payload, kind))
    assert isinstance(err.value, MessageError | NotFound | Conflict)
    assert err.value.message
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == files
    assert {m.name: m.revision for m in server.list(Empty()).models} == revisions


def test_export_import_and_reset(folder: Path) -> None:
    server = _server(folder)
    doc = server.export("a", Empty()).document
    server.import_("c", ImportRequest(document=doc))
    assert _batch(server, "c") == _batch(server, "a")
    with pytest.raises(Conflict):
        server.import_("c", ImportRequest(document=doc))
    with pytest.raises(MessageError):
        server.import_("c", ImportRequest(document=doc[: len(doc) - 10], replace=True))
    assert server.reset("c", Empty()).removed
    assert not (folder / "c.gplvm").exists()
    with pytest.raises(NotFound):
        server.info("c", Empty())


def test_a_corrupt_store_file_is_reported_left_in_place_and_the_rest_served(folder: Path) -> None:
    good = _batch(_server(folder), "a")
    corrupt = folder / "b.gplvm"
    corrupt.write_bytes(corrupt.read_bytes()[:100])
    (folder / "junk.gplvm").write_bytes(b"not a model")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    server = _server(folder)
    listing = server.list(Empty())
    assert [m.name for m in listing.models] == ["a"]
    assert sorted(Path(p.file).name for p in listing.problems) == ["b.gplvm", "junk.gplvm"]
    assert _batch(server, "a") == good
    for op, req in (("info", Empty()), ("set_reference", SetReferenceRequest(taxels=Array.of(np.zeros(254)))),
                    ("reset", Empty())):
        with pytest.raises(Conflict, match="left in place"):
            getattr(server, op)("b", req)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_label_line_answers_as_the_model_and_changes_nothing(folder: Path) -> None:
    server = _server(folder)
    files = {p.name: p.read_bytes() for p in folder.iterdir()}
    taxels = sensor(seed=31).line(POSITIONS, -1.2, 0.1)
    request = decode(encode(LabelLineRequest(taxels=Array.of(taxels), positions_mm=Array.of(POSITIONS),
                                             predict_within_mm=5.0)), LabelLineRequest)
    reply = server.label_line("a", request)
    model = OnlineModel.from_document(server.export("a", Empty()).document)
    direct = model.label_line(taxels, POSITIONS, predict_within_mm=5.0)
    assert (reply.edge_mm, reply.bracketed, reply.revision) == (direct.edge_mm, direct.bracketed, 3)
    assert np.array_equal(reply.r_mm.numpy(), direct.r_mm)
    assert np.array_equal(reply.dissimilarity.numpy(), direct.dissimilarity)
    assert np.array_equal(reply.predicted_r_mm.numpy(), direct.predicted_r_mm, equal_nan=True)
    assert np.isfinite(reply.predicted_r_mm.numpy()).sum() == np.sum(np.abs(direct.r_mm) <= 5.0) > 0
    only_reference = server.label_line("b", request)
    assert only_reference.revision == 1 and np.all(np.isnan(only_reference.predicted_r_mm.numpy()))
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == files
    assert server.info("a", Empty()).revision == 3 and server.info("b", Empty()).revision == 1
