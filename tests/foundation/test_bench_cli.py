"""``edgetrace bench``: the bus section measured for real, bench.json written, missing sections not fatal."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from edgetrace.services import bench

pytestmark = pytest.mark.integration


def _args(out: Path, only: list[str] | None) -> argparse.Namespace:
    return argparse.Namespace(only=only, out=out, quick=True)


def test_bus_section_writes_every_field_with_ratios(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench.run(_args(tmp_path, ["bus"])) == 0
    doc = json.loads((tmp_path / "bench.json").read_text())
    rows = {m["name"]: m for m in doc["measurements"]}
    routed = rows["request/reply through router"]
    baseline = rows["handler in-process"]
    for row in rows.values():
        assert row["section"] == "bus" and row["unit"] == "ms" and row["samples"] > 0
        assert 0 < row["median"] <= row["p95"] <= row["p99"]
    assert routed["baseline"] == "handler in-process"
    assert routed["ratio"] == pytest.approx(routed["median"] / baseline["median"])
    out = capsys.readouterr().out
    assert "request/reply through router" in out and "wrote" in out


def test_a_section_that_does_not_import_is_reported_as_missing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(bench.SECTIONS, "later", "edgetrace.services.not_written_yet.bench")
    assert bench.run(_args(tmp_path, ["later"])) == 1  # asked for by name: an error
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert "later" in doc["missing"] and doc["measurements"] == []
    assert "later: missing" in capsys.readouterr().out
