"""The bridge as a process through a real zenoh router, with the fake controller behind it: the rig keys,
tap events, refusals with nothing sent, recovery after a dropped socket, and (when the sim service
exists) the same events and reply shapes as ``python -m edgetrace.sim``."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import pytest

from edgetrace.shared import keys
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.messages import ErrorReply, decode
from edgetrace.shared.rig_messages import (
    Empty,
    MoveRequest,
    Pose,
    PoseReply,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
)

from .conftest import fast_env
from .fake_controller import FakeController

pytestmark = pytest.mark.integration
RIG = "abb-test"
SIM_RIG = "sim-test"
ROOT = Path(__file__).resolve().parents[2]


class Events:
    """Tap events of one rig, collected from a subscription."""

    def __init__(self, bus, rig: str) -> None:
        self.items: list[TapEvent] = []
        self._changed = threading.Condition()
        bus.subscribe(keys.tap_events(rig), TapEvent, self._on)

    def _on(self, _key: str, event: TapEvent) -> None:
        with self._changed:
            self.items.append(event)
            self._changed.notify_all()

    def wait(self, count: int, timeout_s: float = 10.0) -> list[TapEvent]:
        with self._changed:
            assert self._changed.wait_for(lambda: len(self.items) >= count, timeout=timeout_s), self.items
            return list(self.items)


def raw_request(bus, key: str, payload: dict) -> ErrorReply:
    """Send a hand-built msgpack payload (one a Message could not even be built from); expect an error."""
    replies = list(bus.session.get(key, payload=msgspec.msgpack.encode(payload), timeout=10.0))
    assert replies and replies[0].err is not None, "expected an error reply"
    return decode(replies[0].err.payload.to_bytes(), ErrorReply)


@pytest.fixture
def fake():
    with FakeController() as controller:
        yield controller


@pytest.fixture
def bridge(router, fake):
    router.spawn("edgetrace.services.arm", wait_for="arm", EDGETRACE_RIG=RIG, **fast_env(fake.port))
    return fake


def test_a_tap_through_the_router_gives_the_contracts_events_and_reply(router, bus, bridge):
    fake = bridge
    events = Events(bus, RIG)
    start = bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply)
    assert start == PoseReply(pose=Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0), stopped=False)

    tap = keys.arm(RIG, "tap")
    first = bus.request(tap, TapRequest(pose=Pose(x_mm=-4.0, y_mm=2.0, theta_rad=0.3)), TapReply)
    second = bus.request(tap, TapRequest(pose=Pose(x_mm=-6.0, y_mm=2.0), depth_mm=3.0), TapReply)
    got = events.wait(4)

    assert second.tap_id == first.tap_id + 1
    assert [(e.tap_id, e.phase) for e in got] == [(first.tap_id, "start"), (first.tap_id, "end"),
                                                  (second.tap_id, "start"), (second.tap_id, "end")]
    assert got[0].stamp_s == first.started_s < got[1].stamp_s == first.ended_s
    assert all(e.frames == 0 for e in got) and first.frames == 0
    assert (first.pose.x_mm, first.pose.y_mm) == pytest.approx((-4.0, 2.0), abs=1e-4)
    assert first.pose.theta_rad == pytest.approx(0.3, abs=1e-5)
    assert got[0].pose.x_mm == pytest.approx(-4.0, abs=1e-4)
    assert [round(m.fields[2], 3) for m in fake.moves] == [0.0, 5.0, 0.0, 0.0, 3.0, 0.0]

    moved = bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=-1.0, y_mm=-1.0)), PoseReply)
    assert (moved.pose.x_mm, moved.pose.y_mm, moved.stopped) == pytest.approx((-1.0, -1.0, False), abs=1e-4)


BAD_REQUESTS: list[tuple[str, dict[str, Any], str, str]] = [
    ("tap", {"pose": {"x_mm": math.nan, "y_mm": 0.0}}, "bad_message", "x_mm must be finite"),
    ("move", {"pose": {"x_mm": 0.0, "y_mm": math.inf}}, "bad_message", "y_mm must be finite"),
    ("tap", {"pose": {"x_mm": "far", "y_mm": 0.0}}, "bad_message", "Expected `float`, got `str`"),
    ("move", {"pose": [0.0, 0.0]}, "bad_message", "Expected `object`, got `array`"),
    ("tap", {"pose": {"x_mm": 0.0}}, "bad_message", "missing required field `y_mm`"),
    ("tap", {"pose": {"x_mm": 0.0, "y_mm": 0.0}, "depth_mm": 12.0}, "bad_message",
     "depth_mm must be in (0, 10]"),
    ("tap", {"pose": {"x_mm": 80.0, "y_mm": 0.0}}, "unsafe", "x_max_mm = 50"),
    ("move", {"pose": {"x_mm": 0.0, "y_mm": -140.0}}, "unsafe", "y_min_mm = -100"),
    ("tap", {"pose": {"x_mm": 0.0, "y_mm": 0.0}, "depth_mm": 9.5}, "unsafe", "z_floor_mm = 8"),
    ("move", {"pose": {"x_mm": 0.0, "y_mm": 0.0, "theta_rad": 2.0}}, "unsafe", "max_rotation_deg = 90"),
]


def test_bad_and_unsafe_requests_are_refused_and_nothing_reaches_the_controller(router, bus, bridge):
    """One bridge for every case (a process per case would cost seconds each)."""
    fake = bridge
    sent_before = len(fake.received)
    for op, payload, code, says in BAD_REQUESTS:
        error = raw_request(bus, keys.arm(RIG, op), payload)
        assert (error.code, says in error.message) == (code, True), (op, payload, error)
    assert fake.moves == [] and len(fake.received) == sent_before
    bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-1.0, y_mm=0.0)), TapReply)
    assert len(fake.moves) == 3  # and the bridge still serves good requests


def test_the_socket_dropped_mid_tap_fails_the_tap_and_latches_until_clear(router, bus, bridge):
    fake = bridge
    events = Events(bus, RIG)
    fake.drop_during_move(2)  # halfway through the press
    with pytest.raises(RemoteError) as info:
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-8.0, y_mm=0.0)), TapReply)
    assert info.value.code == "hardware"
    assert "tap press leg of the tap failed" in info.value.message
    assert "nothing was resent" in info.value.message
    failed = events.wait(2)
    assert [e.phase for e in failed] == ["start", "failed"] and failed[0].tap_id == failed[1].tap_id
    assert fake.connections == 2

    moves = len(fake.moves)
    with pytest.raises(RemoteError, match="a hardware error is latched") as refused:
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-9.0, y_mm=0.0)), TapReply)
    assert (refused.value.code, refused.value.field) == ("unsafe", "fault")
    held = bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply)
    assert held.stopped and "tap press leg of the tap failed" in held.fault
    assert len(fake.moves) == moves
    cleared = bus.request(keys.arm(RIG, "clear"), Empty(), PoseReply)
    assert (cleared.stopped, cleared.fault) == (False, "")

    again = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-9.0, y_mm=0.0)), TapReply)
    assert again.tap_id == failed[0].tap_id + 1
    assert [e.phase for e in events.wait(4)[2:]] == ["start", "end"]
    # the press finished on the controller: the bridge lifted out of the object before travelling
    assert [round(m.fields[2], 3) for m in fake.moves] == [0.0, 5.0, 0.0, 0.0, 5.0, 0.0]
    assert [round(m.fields[0], 3) for m in fake.moves[2:4]] == [-8.0, -9.0]


def test_stop_holds_every_motion_until_clear(router, bus, bridge):
    fake = bridge
    events = Events(bus, RIG)
    stopped = bus.request(keys.arm(RIG, "stop"), StopRequest(reason="operator"), PoseReply)
    assert stopped.stopped is True
    with pytest.raises(RemoteError, match="a stop is in force \\(operator\\)") as info:
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-2.0, y_mm=0.0)), TapReply)
    assert (info.value.code, info.value.field) == ("unsafe", "stopped")
    with pytest.raises(RemoteError, match="send arm/clear"):
        bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=-2.0, y_mm=0.0)), PoseReply)
    assert bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply).stopped is True
    assert fake.moves == []
    assert bus.request(keys.arm(RIG, "clear"), Empty(), PoseReply).stopped is False
    reply = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=-2.0, y_mm=0.0)), TapReply)
    assert len(fake.moves) == 3
    # the refused tap published nothing and used no id, as in the sim service
    assert [(e.tap_id, e.phase) for e in events.wait(2)] == [(1, "start"), (1, "end")] and reply.tap_id == 1


def _shape(msg: msgspec.Struct) -> dict[str, str]:
    return {f: type(getattr(msg, f)).__name__ for f in msg.__struct_fields__}


def _refusal(bus, key: str, request, reply_type) -> tuple[str, str | None]:
    with pytest.raises(RemoteError) as info:
        bus.request(key, request, reply_type, timeout_s=30.0)
    return info.value.code, info.value.field


@pytest.mark.skipif(not (ROOT / "sim" / "__main__.py").exists(), reason="the sim service does not exist yet")
def test_the_bridge_and_the_sim_service_answer_alike(router, bus, bridge):
    """Same keys, reply and event shapes, tap ids and refusals: the sim and the ABB bridge side by side."""
    router.spawn("edgetrace.sim", wait_for="sim", EDGETRACE_RIG=SIM_RIG)
    replies, events, refusals = {}, {}, {}
    for rig in (RIG, SIM_RIG):
        collected = Events(bus, rig)
        time.sleep(0.1)  # let the subscription reach the router before the first event
        tap = keys.arm(rig, "tap")
        unsafe = _refusal(bus, tap, TapRequest(pose=Pose(x_mm=400.0, y_mm=0.0)), TapReply)
        bus.request(keys.arm(rig, "stop"), StopRequest(reason="parity"), PoseReply)
        stopped = _refusal(bus, tap, TapRequest(pose=Pose(x_mm=-1.0, y_mm=0.0)), TapReply)
        assert bus.request(keys.arm(rig, "clear"), Empty(), PoseReply).stopped is False
        refusals[rig] = (unsafe, stopped)
        replies[rig] = bus.request(tap, TapRequest(pose=Pose(x_mm=-1.0, y_mm=0.0)), TapReply, timeout_s=60.0)
        events[rig] = collected.wait(2, timeout_s=60.0)
    abb, sim = replies[RIG], replies[SIM_RIG]
    assert refusals[RIG] == refusals[SIM_RIG] == (("unsafe", "pose.x_mm"), ("unsafe", "stopped"))
    assert _shape(abb) == _shape(sim)
    assert abb.tap_id == sim.tap_id == 1  # refused taps used no id on either
    assert [e.phase for e in events[RIG]] == [e.phase for e in events[SIM_RIG]] == ["start", "end"]
    for rig, reply in replies.items():
        assert {e.tap_id for e in events[rig]} == {reply.tap_id}
        assert events[rig][0].stamp_s == reply.started_s and events[rig][1].stamp_s == reply.ended_s
        assert events[rig][1].frames == reply.frames
    assert abb.frames == 0 and sim.frames > 0
    for rig in (RIG, SIM_RIG):
        pose = bus.request(keys.arm(rig, "pose"), Empty(), PoseReply)
        assert _shape(pose) == _shape(PoseReply(pose=Pose(x_mm=0, y_mm=0)))
