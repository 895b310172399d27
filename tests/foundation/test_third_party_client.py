"""docs/examples/third_party_client.py, which uses only zenoh, msgpack and numpy, lists, inspects, predicts
and exports against a live model server (real router, `python -m edgetrace.services.model`), importing no
edgetrace module; and the document's claims about wildcards and replies hold on the live bus."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import numpy as np
import pytest

from edgetrace.services.model.client import ModelClient
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import schema
from edgetrace.shared.bus import Bus

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "docs" / "examples" / "third_party_client.py"
EDGETRACE_PACKAGES = {"shared", "services", "sim", "tests"}
POSITIONS = np.linspace(-10.0, 10.0, 21)


def _train(bus: Bus, name: str) -> tuple[ModelClient, np.ndarray]:
    """A model with a reference and two lines from the synthetic sensor, and three probe taps."""
    sensor = EdgeSensor(noise_px=1.0, seed=11)
    client = ModelClient(bus, name)
    client.set_reference(sensor.tap(0.0))
    for edge, angle in ((1.3, 0.0), (-2.1, 0.35)):
        assert client.add_line(sensor.line(POSITIONS, edge, angle), POSITIONS).added
    return client, np.array([sensor.tap(r) for r in (-4.0, 0.5, 3.0)])


def _run_client(tmp_path: Path, endpoint: str, taps: np.ndarray) -> tuple[dict[str, Any], set[str]]:
    """Run the example from a folder holding only it and the taps, without PYTHONPATH; return its
    results by name and the top-level packages it imported."""
    work = tmp_path / "client"
    work.mkdir()
    shutil.copy(SCRIPT, work / SCRIPT.name)
    np.save(work / "taps.npy", taps)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH" and not k.startswith("EDGETRACE_")}
    out = subprocess.run([sys.executable, "-X", "importtime", SCRIPT.name, "--connect", endpoint,
                          "--model", "contour", "--taxels", "taps.npy"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    imported = {line.rsplit("|", 1)[1].strip().split(".")[0] for line in out.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}
    results = {r["what"]: r["value"] for r in map(json.loads, out.stdout.splitlines())}
    return results, imported


def test_a_client_with_only_zenoh_and_msgpack_follows_the_document(router: Any, tmp_path: Path) -> None:
    router.spawn("edgetrace.services.model", wait_for="model",
                 EDGETRACE_MODEL_STORE_DIR=str(tmp_path / "store"))
    with Bus(router.config) as bus:
        client, taps = _train(bus, "contour")
        ModelClient(bus, "other").set_reference(taps[0])
        results, imported = _run_client(tmp_path, router.endpoint, taps)
        info = client.info()
        one = client.predict(taps[0])
        batch = client.predict_batch(taps)
        document = client.export()
    assert {"zenoh", "msgpack", "numpy"} <= imported
    assert imported & EDGETRACE_PACKAGES == set()
    assert results["list"] == ["contour", "other"]
    assert results["info"] == {"name": "contour", "n_taps": info.n_taps, "n_lines": 2,
                               "revision": info.revision}
    assert results["predict"] == {"r_mm": one.r_mm, "phi": one.phi, "r_sd_mm": one.r_sd_mm,
                                  "revision": info.revision}
    assert results["predict_batch"]["r_mm"] == [p.r_mm for p in batch]
    assert results["predict_batch"]["r_sd_mm"] == [p.r_sd_mm for p in batch]
    assert results["export"] == {"bytes": len(document), "format": "edgetrace-gplvm", "taps": info.n_taps,
                                 "revision": info.revision}
    assert results["error"]["code"] == "not_found" and "no-such-model" in results["error"]["text"]


def _validate(kind: str, payload: bytes) -> dict[str, Any]:
    shipped = json.loads((ROOT / "docs" / "schema" / f"{kind}.json").read_text())
    value = msgpack.unpackb(payload)
    jsonschema.validators.validator_for(shipped)(shipped).validate(schema.to_json_form(value))
    return value


def test_live_replies_match_the_schemas_and_wildcards_act_as_documented(router: Any, tmp_path: Path) -> None:
    router.spawn("edgetrace.services.model", wait_for="model",
                 EDGETRACE_MODEL_STORE_DIR=str(tmp_path / "store"))
    with Bus(router.config) as bus:
        _client, taps = _train(bus, "contour")
        session = bus.session
        empty = msgpack.packb({"v": 1})
        for key, request, kind in (
            ("edgetrace/@v1/models/list", empty, "ModelList"),
            ("edgetrace/@v1/model/contour/info", empty, "ModelInfo"),
            ("edgetrace/@v1/model/contour/predict",
             msgpack.packb({"v": 1, "taxels": {"dtype": "float64", "shape": [254],
                                               "data": taps[0].astype("<f8").tobytes()}}), "PredictionReply"),
            ("edgetrace/@v1/model/contour/export", empty, "ExportReply"),
        ):
            [reply] = list(session.get(key, payload=request, timeout=10.0))
            assert reply.ok is not None and str(reply.ok.key_expr) == key
            value = _validate(kind, reply.ok.payload.to_bytes())
            if kind == "ExportReply":
                _validate("ModelDocument", value["document"])
        [missing] = list(session.get("edgetrace/@v1/model/nobody/info", payload=empty, timeout=10.0))
        assert missing.err is not None
        assert _validate("ErrorReply", missing.err.payload.to_bytes())["code"] == "not_found"
        [wild] = list(session.get("edgetrace/@v1/model/*/info", payload=empty, timeout=10.0))
        assert wild.err is not None and msgpack.unpackb(wild.err.payload.to_bytes())["code"] == "invalid_name"
        assert list(session.get("edgetrace/**", timeout=5.0)) == []
        listed = [r.ok for r in session.get("edgetrace/@v1/**", payload=empty, timeout=10.0)
                  if r.ok is not None]
        assert [str(sample.key_expr) for sample in listed] == ["edgetrace/@v1/models/list"]  # its own key
        assert [m["name"] for m in msgpack.unpackb(listed[0].payload.to_bytes())["models"]] == ["contour"]
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("edgetrace/@v1/@alive/**", timeout=5.0)
                  if r.ok is not None]
        assert any(t.startswith("edgetrace/@v1/@alive/-/model/") for t in tokens)  # rig-less
        hidden = session.liveliness().get("edgetrace/@v1/**", timeout=5.0)
        assert [r for r in hidden if r.ok is not None] == []
