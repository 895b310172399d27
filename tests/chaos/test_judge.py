"""The fuzz judge fails what it must: through a real router, a queryable that accepts anything, one that
changes state on a refused request, and one that never answers are each counted as lost; a guarded
queryable (edgetrace.shared.bus) passes the same fuzz."""

from __future__ import annotations

import threading

import pytest
import zenoh

from edgetrace.services.chaos.fuzz import fuzz
from edgetrace.services.chaos.targets import Target
from edgetrace.shared import keys, protocol
from edgetrace.shared.bus import Bus
from edgetrace.shared.messages import ErrorReply, encode
from edgetrace.shared.rig_messages import Pose, PoseReply, StopRequest

pytestmark = pytest.mark.integration
STOP = next(e for e in protocol.ENDPOINTS if e.fixed.get("op") == "stop")
KEY = f"{keys.PREFIX}/test/chaos/stop"


class Counter:
    """State a queryable changes, shown to the judge as its snapshot."""

    def __init__(self) -> None:
        self.count = 0
        self.lock = threading.Lock()

    def bump(self) -> None:
        with self.lock:
            self.count += 1

    def snapshot(self) -> dict[str, object]:
        with self.lock:
            return {"count": self.count}


def _target() -> Target:
    return Target("test/stop", KEY, StopRequest(reason="judge"), STOP, timeout_s=2.0)


def _declare(bus: Bus, on_query) -> None:  # type: ignore[no-untyped-def]
    bus._entities.append(bus.session.declare_queryable(KEY, on_query))


def _wait_served(bus: Bus) -> None:
    """Until the router routes a query to the queryable (declarations travel asynchronously)."""
    for _ in range(200):
        if list(bus.session.get(KEY, payload=encode(StopRequest()), timeout=0.5)):
            return
    raise AssertionError(f"{KEY} never answered")


def test_a_queryable_that_accepts_anything_loses_every_invalid_request(router, bus: Bus) -> None:
    state = Counter()

    def accept(query: zenoh.Query) -> None:
        with query:
            query.reply(KEY, encode(PoseReply(pose=Pose(x_mm=0.0, y_mm=0.0))))

    with Bus(router.config) as server:
        _declare(server, accept)
        _wait_served(bus)
        result = fuzz(bus, _target(), 40, 9, state.snapshot, lambda: None)
    assert result.lost > 0 and any("answered as valid" in f for f in result.failures)


def test_a_refused_request_that_changes_state_is_lost(router, bus: Bus) -> None:
    state = Counter()

    def refuse_but_act(query: zenoh.Query) -> None:
        with query:
            state.bump()
            query.reply_err(encode(ErrorReply(code="bad_message", message="refused, but acted")))

    with Bus(router.config) as server:
        _declare(server, refuse_but_act)
        _wait_served(bus)
        result = fuzz(bus, _target(), 20, 9, state.snapshot, lambda: None)
    assert result.survived < result.tried and any("state changed" in f for f in result.failures)


def test_a_queryable_that_never_answers_is_lost(router, bus: Bus) -> None:
    with Bus(router.config) as server:
        server._entities.append(server.session.declare_queryable(KEY, lambda q: None))
        result = fuzz(bus, _target(), 3, 9, Counter().snapshot, lambda: None)
    assert result.lost == 3 and all("no reply" in f or "zenoh error" in f for f in result.failures)


def test_the_guarded_bus_passes_the_same_fuzz(router, bus: Bus) -> None:
    state = Counter()

    def stop(req: StopRequest) -> PoseReply:
        state.bump()
        return PoseReply(pose=Pose(x_mm=0.0, y_mm=0.0), stopped=True)

    with Bus(router.config) as server:
        server.serve(KEY, StopRequest, stop, side_effect=True)
        _wait_served(bus)
        state.count = 0
        result = fuzz(bus, _target(), 60, 9, state.snapshot, lambda: None, cap=100)
    assert result.tried == 60 and result.lost == 0, result.failures
    assert result.side_effects == result.valid == state.count > 0  # each valid stop acted, and only those
