"""The model server's size bounds: a model never grows past MAX_MODEL_TAPS, and a document above it is
refused at import; both before any fit, with nothing changed."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest

from edgetrace.services.model import server as server_module
from edgetrace.services.model.server import ModelServer
from edgetrace.services.model.settings import ModelSettings
from edgetrace.shared.errors import Conflict, MessageError
from edgetrace.shared.messages import Array
from edgetrace.shared.model_messages import (
    DOCUMENT_FORMAT,
    DOCUMENT_VERSION,
    MAX_MODEL_TAPS,
    AddLineRequest,
    ImportRequest,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import N_TAXELS, Empty

from .helpers import POSITIONS, lines, sensor


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_line_that_would_pass_the_model_size_limit_is_refused_before_fitting(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    server = ModelServer(ModelSettings(store_dir=str(tmp_path)))
    s = sensor()
    server.set_reference("a", SetReferenceRequest(taxels=Array.of(s.tap(0.0))))
    line = AddLineRequest(taxels=Array.of(lines(s, 1)[0]), positions_mm=Array.of(POSITIONS))
    monkeypatch.setattr(server_module, "MAX_MODEL_TAPS", len(POSITIONS))  # the reference + 21 is one too many
    before = _files(tmp_path)
    with pytest.raises(Conflict) as refused:
        server.add_line("a", line)
    k = len(POSITIONS)
    assert refused.value.field == "taxels"
    assert f"holds 1 taps; {k} more would pass the limit of {k} taps" in refused.value.message
    assert _files(tmp_path) == before and server.info("a", Empty()).revision == 1
    monkeypatch.setattr(server_module, "MAX_MODEL_TAPS", len(POSITIONS) + 1)
    assert server.add_line("a", line).added


def test_a_document_above_the_model_size_limit_is_refused_at_import(tmp_path: Path) -> None:
    server = ModelServer(ModelSettings(store_dir=str(tmp_path)))
    n = MAX_MODEL_TAPS + 1
    document = msgspec.msgpack.encode({
        "v": 1, "format": DOCUMENT_FORMAT, "doc_version": DOCUMENT_VERSION, "name": "big", "sigma_n": 1.0,
        "revision": 1, "created_s": 0.0, "updated_s": 0.0, "taxels": Array.of(np.zeros((n, N_TAXELS))),
        "r_mm": Array.of(np.zeros(n)), "line": Array.of(np.full(n, -1.0)), "lines": [],
        "log_sigma_f": None, "log_l_r": None, "log_l_phi": 0.0})
    with pytest.raises(MessageError) as refused:
        server.import_("big", ImportRequest(document=document))
    assert refused.value.field == "taxels"
    assert f"at most {MAX_MODEL_TAPS} rows; got {n}" in refused.value.message
    assert list(tmp_path.iterdir()) == []
