"""The fast subset of ``make chaos`` on a live stack (the sim profile from the local launcher, real router,
real processes): a few hundred fuzzed requests over every queryable, one kill -9 (the model server during
add_line: no acknowledged write lost), and every corrupted-file kind; nothing may be lost. The report
files are written as ``make chaos`` writes them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edgetrace.services.chaos import campaign, report
from edgetrace.shared import protocol

pytestmark = pytest.mark.integration
QUERYABLES = [e for e in protocol.ENDPOINTS if e.kind == "queryable" and e.request is not None]


def test_the_fast_campaign_loses_nothing(tmp_path: Path) -> None:
    plan = campaign.Plan(per_target=12, seed=3, run_kills=(), model_kills=1, flips=0,
                         files_in_process=False)
    rows = campaign.run(plan, workdir=tmp_path / "work")
    report.write(rows, tmp_path / "out", "pytest fast subset", 1.0, {"per_target": plan.per_target})

    lost = [r for r in rows if r.lost or r.survived < r.tried]
    assert lost == [], "\n".join(f"{r.section} {r.what}: {r.note}" for r in lost)
    fuzzed = {r.what for r in rows if r.section == "fuzz"}
    keyed = sum(1 for e in QUERYABLES if e.keyed)  # a model name or tap id in the key: bad ones too
    assert len(fuzzed) == len(QUERYABLES) + keyed + 2  # and the wildcard, and the services' pids
    sums = report.totals(rows)
    assert sums["fuzz"]["tried"] >= 250
    assert sums["kill -9"] == {"tried": 1, "survived": 1, "lost": 0}
    assert sums["corrupted file"]["tried"] >= 17 and sums["corrupted file"]["lost"] == 0
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["ok"] is True and len(doc["rows"]) == len(rows)
    assert "| **total** |" in (tmp_path / "out" / "REPORT.md").read_text()
