"""The model server as a real process behind a real router: reference, lines, predictions, errors,
restart with identical answers, and the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from edgetrace.services.model.client import ModelClient
from edgetrace.services.model.results import LineLabels
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import MessageError, RemoteError
from edgetrace.shared.keys import ModelOp
from edgetrace.shared.messages import Array, ErrorReply, decode

from .helpers import POSITIONS, lines, probes, sensor

pytestmark = pytest.mark.integration


def _raw_error(bus: Bus, key: str, fields: Mapping[str, object]) -> ErrorReply:
    """Send an unchecked request (as a careless client could) and return the error reply."""
    replies = list(bus.session.get(key, payload=msgspec.msgpack.encode({"v": 1, **fields}), timeout=10.0))
    assert replies and replies[0].err is not None
    return decode(replies[0].err.payload.to_bytes(), ErrorReply)


def _answers(bus: Bus, taxels: np.ndarray) -> tuple[object, ...]:
    client = ModelClient(bus, "proc")
    return (client.info().revision, client.predict_batch(taxels), client.predict(taxels[0]), client.export())


def test_a_model_served_across_a_restart_answers_identically(router: Any, tmp_path: Path) -> None:
    env = {"EDGETRACE_MODEL_STORE_DIR": str(tmp_path)}
    proc = router.spawn("edgetrace.services.model", wait_for="model", **env)
    s = sensor()
    taxels, r = probes(s)
    with Bus(router.config) as bus:
        client = ModelClient(bus, "proc")
        assert client.set_reference(s.tap(0.0)).revision == 1
        for line in lines(s):
            assert client.add_line(line, POSITIONS).added
        before = _answers(bus, taxels)
        assert before[0] == 3
        line = sensor(seed=41).line(POSITIONS, 0.7)
        with pytest.raises(MessageError, match="edge_mm"):  # refused at the client, nothing sent
            client.add_line(line, POSITIONS, float("nan"))
        given = ModelClient(bus, "given")  # an edge the caller found (rules.EnergyLabels) crosses the bus
        given.set_reference(s.tap(0.0))
        placed = given.add_line(line, POSITIONS, -1.25)
        assert placed.added and placed.edge_mm == -1.25 and np.allclose(placed.r_mm, POSITIONS + 1.25)
        labels = client.label_line(line, POSITIONS, predict_within_mm=4.0)
        assert isinstance(labels, LineLabels) and labels.revision == 3 and labels.bracketed
        near = np.flatnonzero(np.abs(labels.r_mm) <= 4.0)
        assert [labels.predicted_r_mm[i] for i in near] == [client.predict(line[i]).r_mm for i in near]
        assert np.mean(np.abs([p.r_mm for p in before[1]] - r)) < 1.0  # type: ignore[attr-defined]
        with pytest.raises(MessageError):
            client.predict(np.zeros(253))  # not (dx, dy) pairs: refused before it is sent
        with pytest.raises(RemoteError) as other_tip:
            client.predict(np.zeros(200))  # a 100-pin tap: a valid message, not this model's sensor
        assert (other_tip.value.code, other_tip.value.field) == ("bad_message", "taxels")
        assert "254 values per tap" in other_tip.value.message and "got 200" in other_tip.value.message
        for op, fields, field in (
            (ModelOp.PREDICT, {"taxels": Array.of(np.zeros(253))}, "taxels"),
            (ModelOp.PREDICT, {"taxels": Array.of(np.zeros(200))}, "taxels"),
            (ModelOp.PREDICT, {"taxels": Array.of(np.full(254, np.nan))}, "taxels"),
            (ModelOp.ADD_LINE, {"taxels": Array.of(np.zeros((3, 254))),
                                "positions_mm": Array.of(np.array([0.0, 0.0, 1.0]))}, "positions_mm"),
            (ModelOp.ADD_LINE, {"taxels": Array.of(np.zeros((1, 254))),
                                "positions_mm": Array.of(np.zeros(1))}, "taxels"),
            (ModelOp.ADD_LINE, {"taxels": Array.of(np.zeros((3, 254))),
                                "positions_mm": Array.of(np.array([0.0, 1.0, 2.0])), "edge_mm": math.nan},
             "edge_mm"),
        ):
            err = _raw_error(bus, keys.model("proc", op), fields)
            assert (err.code, err.field) == ("bad_message", field) and "must" in err.message
        with pytest.raises(RemoteError) as remote:
            ModelClient(bus, "nobody").predict(taxels[0])
        assert remote.value.code == "not_found"
        truncated = {"document": b"\x8e\xa6form", "replace": True}
        assert _raw_error(bus, keys.model("proc", ModelOp.IMPORT), truncated).code == "bad_message"
        assert _answers(bus, taxels) == before
    file_bytes = (tmp_path / "proc.gplvm").read_bytes()
    proc.terminate()
    assert proc.wait(timeout=10) == 0
    router.spawn("edgetrace.services.model", wait_for="model", **env)
    with Bus(router.config) as bus:
        assert _answers(bus, taxels) == before
        assert [m.name for m in ModelClient.list(bus).models] == ["given", "proc"]
        assert [ln.edge_mm for ln in ModelClient(bus, "given").info().lines] == [-1.25]
    assert (tmp_path / "proc.gplvm").read_bytes() == file_bytes
    out = subprocess.run([sys.executable, "-m", "edgetrace.services.cli", "model", "info", "proc",
                          "--connect", router.endpoint],
                         capture_output=True, text=True, timeout=60, check=True)
    assert json.loads(out.stdout)["revision"] == 3
    np.save(tmp_path / "tap.npy", taxels[0])
    out = subprocess.run([sys.executable, "-m", "edgetrace.services.cli", "model", "predict", "proc",
                          str(tmp_path / "tap.npy"), "--connect", router.endpoint],
                         capture_output=True, text=True, timeout=60, check=True)
    assert json.loads(out.stdout)["r_mm"] == before[2].r_mm  # type: ignore[attr-defined]
