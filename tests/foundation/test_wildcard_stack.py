"""A stray ``get edgetrace/@v1/**`` on a live stack (real router; sim, pins, model server and coordinator as
processes) changes nothing: every side-effecting queryable refuses it, the read-only ones answer it."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from edgetrace.shared import keys, protocol
from edgetrace.shared.bus import Bus
from edgetrace.shared.coordinator_messages import RunProgress, RunStatus
from edgetrace.shared.messages import ErrorReply, decode, encode
from edgetrace.shared.model_messages import ModelInfo, ModelList, SetReferenceRequest
from edgetrace.shared.rig_messages import (
    Empty,
    MoveRequest,
    Pose,
    PoseReply,
    TapEvent,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    Truth,
)
from edgetrace.shared.sim_messages import SetStimulus

pytestmark = pytest.mark.integration
RIG = "sim"
NEUTRAL_LOGGED = "neutral frame captured"
# every queryable of the stack that changes state (the stack serves every one the protocol lists)
SIDE_EFFECTS = sum(1 for e in protocol.ENDPOINTS if e.side_effect)
ROOT = Path(__file__).resolve().parents[2]


def spawn_logged(router, module: str, log: Path, wait_for: str, **env: str) -> None:
    """Start ``python -m module`` on the router with its log in ``log``; wait for its liveliness token."""
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", module], env=router.env(**env), cwd=ROOT,
                                stdout=out, stderr=subprocess.STDOUT)
    router.children.append(proc)
    with Bus(router.config) as b:
        b.wait_alive([wait_for], timeout_s=60.0)


def _stray_get(bus: Bus, payload: bytes | None) -> tuple[set[str], list[ErrorReply]]:
    """What one plain ``get edgetrace/@v1/**`` gets: the keys answered, and the error replies."""
    answered: set[str] = set()
    errors: list[ErrorReply] = []
    for reply in bus.session.get(f"{keys.PREFIX}/**", payload=payload, timeout=20.0,
                                 consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is not None:
            answered.add(str(reply.ok.key_expr))
        else:
            errors.append(decode(reply.err.payload.to_bytes(), ErrorReply))
    return answered, errors


def _state(bus: Bus, store: Path, runs: Path) -> dict[str, object]:
    """Everything a stray query could have changed, as seen from outside the services."""
    return {
        "pose": bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply),
        "truth": bus.request(keys.sim_truth(RIG), Empty(), Truth).name,
        "status": bus.request(keys.coordinator(RIG, "status"), Empty(), RunStatus),
        "models": [(m.name, m.revision, m.n_taps) for m in
                   bus.request(keys.models_list(), Empty(), ModelList).models],
        "files": {p.name: p.read_bytes() for p in sorted(store.iterdir())},
        "runs": sorted(p.name for p in runs.rglob("*")) if runs.exists() else [],
    }


def test_a_wildcard_get_on_a_live_stack_changes_nothing(router, bus: Bus, tmp_path: Path) -> None:
    store, runs, pins_log = tmp_path / "models", tmp_path / "runs", tmp_path / "pins.log"
    router.spawn("edgetrace.services.model", wait_for="model", EDGETRACE_MODEL_STORE_DIR=str(store))
    router.spawn("edgetrace.sim", wait_for="sim")
    spawn_logged(router, "edgetrace.services.pins", pins_log, "pins")
    router.spawn("edgetrace.services.coordinator", wait_for="coordinator",
                 EDGETRACE_COORDINATOR_OUT_ROOT=str(runs))

    bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="circle", seed=2), Truth, timeout_s=30.0)
    tap = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-3.0, y_mm=0.0)), TapReply,
                      timeout_s=30.0)
    taxels = bus.request(keys.tap_taxels(RIG, tap.tap_id), TaxelsRequest(timeout_s=10.0), TapTaxels,
                         timeout_s=15.0)
    bus.request(keys.model("contour", "set_reference"), SetReferenceRequest(taxels=taxels.taxels), ModelInfo,
                timeout_s=30.0)
    bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=7.0, y_mm=-4.0, theta_rad=0.3)), PoseReply,
                timeout_s=30.0)
    events: list[object] = []
    bus.subscribe(keys.tap_events(RIG), TapEvent, lambda _k, m: events.append(m))
    bus.subscribe(keys.coordinator(RIG, "progress"), RunProgress, lambda _k, m: events.append(m))
    before = _state(bus, store, runs)
    neutrals = pins_log.read_text().count(NEUTRAL_LOGGED)

    for payload in (None, encode(Empty()), b"\x80"):  # no payload; {"v": 1}; the empty map {}
        answered, errors = _stray_get(bus, payload)
        refused = [e for e in errors if e.field == "key" and "changes state" in e.message]
        assert len(refused) == SIDE_EFFECTS, [e.message for e in errors]
        assert all(e.code == "bad_message" for e in refused)
        assert {keys.arm(RIG, "pose"), keys.sim_truth(RIG), keys.models_list(),
                keys.coordinator(RIG, "status")} <= answered

    after = _state(bus, store, runs)
    assert after == before
    assert not after["pose"].stopped  # type: ignore[attr-defined]
    assert after["models"] == [("contour", 1, 1)]
    assert pins_log.read_text().count(NEUTRAL_LOGGED) == neutrals
    # the stack still acts on explicit requests to the exact keys, and a tap's events flow as before
    moved = bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=0.0, y_mm=-4.0)), PoseReply,
                        timeout_s=30.0)
    assert moved.pose.x_mm == pytest.approx(0.0, abs=0.5)  # the sim reaches within its noise
    assert events == []
    seen = threading.Event()
    bus.subscribe(keys.tap_events(RIG), TapEvent, lambda _k, m: seen.set())
    bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-3.0, y_mm=0.0)), TapReply, timeout_s=30.0)
    assert seen.wait(timeout=10.0)
