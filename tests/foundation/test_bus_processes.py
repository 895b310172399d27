"""The bus across real processes on a real router: replies, typed errors, liveliness, signals, bad input."""

from __future__ import annotations

import math
import os
import struct
import threading
import time

import msgpack
import numpy as np
import pytest
from stack_services import EchoReply, EchoRequest, key

from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import NoResponder, RemoteError, RequestTimeout
from edgetrace.shared.messages import Array, ErrorReply, decode, encode
from edgetrace.shared.rig_messages import N_TAXELS, Pose

pytestmark = pytest.mark.integration
SERVICE_MODULE = "tests.foundation.stack_services"


@pytest.fixture
def echo(router, bus: Bus):
    """An echo service process named 'alpha' on the router."""
    return router.spawn(SERVICE_MODULE, "echo", "alpha", wait_for="alpha")


def _raw_query(bus: Bus, key_expr: str, payload: bytes) -> ErrorReply:
    replies = list(bus.session.get(key_expr, payload=payload, timeout=10.0))
    assert len(replies) == 1 and replies[0].err is not None, "a bad request must get exactly one error reply"
    return decode(replies[0].err.payload.to_bytes(), ErrorReply)


def _alive_now(router) -> set[str]:
    """Services alive, asked from a fresh session: a liveliness get on a session that also has a
    liveliness subscriber sometimes comes back empty (zenoh 1.10; see Bus.watch_alive)."""
    with Bus(router.config) as other:
        return {t.service for t in other.alive()}


def test_request_reply_round_trip(echo, bus: Bus) -> None:
    values = np.random.default_rng(1).normal(size=N_TAXELS)
    reply = bus.request(key("alpha", "echo"), EchoRequest(values=Array.of(values), text="hi"), EchoReply)
    np.testing.assert_array_equal(reply.values.numpy(), values)
    assert reply.text == "hi"
    assert reply.pid == echo.pid != os.getpid()


def test_error_replies_arrive_as_typed_errors(echo, bus: Bus) -> None:
    req = EchoRequest(values=Array.of(np.zeros(3)), text="no")
    with pytest.raises(RemoteError) as refused:
        bus.request(key("alpha", "fail"), req, EchoReply)
    assert (refused.value.code, refused.value.field) == ("conflict", "text")
    assert "refused 'no' on purpose" in refused.value.message
    assert refused.value.key == key("alpha", "fail")
    with pytest.raises(RemoteError) as bug:
        bus.request(key("alpha", "boom"), req, EchoReply)
    assert bug.value.code == "internal" and "RuntimeError: an unexpected bug" in bug.value.message


def test_a_request_to_nobody_fails_fast(router, bus: Bus) -> None:
    start = time.monotonic()
    with pytest.raises(NoResponder, match="nobody answered"):
        bus.request(
            key("nobody", "echo"), EchoRequest(values=Array.of(np.zeros(1))), EchoReply, timeout_s=30.0
        )
    # a correctness bound, not a benchmark: it must not wait for the 30 s timeout
    assert time.monotonic() - start < 10.0


def test_a_slow_reply_is_a_timeout(echo, bus: Bus) -> None:
    req = EchoRequest(values=Array.of(np.zeros(1)), delay_s=3.0)
    with pytest.raises(RequestTimeout):
        bus.request(key("alpha", "echo"), req, EchoReply, timeout_s=0.3)


def test_liveliness_appears_and_disappears_when_the_process_is_killed(router, bus: Bus) -> None:
    events: list[tuple[str, bool]] = []
    gone = threading.Event()

    def on_token(token, present: bool) -> None:
        if token.service == "beta":
            events.append((token.instance, present))
            if not present:
                gone.set()

    bus.watch_alive(on_token)
    proc = router.spawn(SERVICE_MODULE, "echo", "beta", wait_for="beta")
    assert "beta" in _alive_now(router)
    proc.kill()
    proc.wait(timeout=10)
    assert gone.wait(timeout=10.0), "the token of a killed process must vanish"
    assert [present for _, present in events] == [True, False]
    assert events[0][0].endswith(f"-{proc.pid}")
    assert "beta" not in _alive_now(router)


def test_sigterm_exits_within_one_second(echo) -> None:
    echo.terminate()
    echo.wait(timeout=1.0)  # raises TimeoutExpired on a hang: a correctness bound, not a benchmark
    assert echo.returncode == 0


def test_a_malformed_message_gets_an_error_reply_and_the_service_keeps_serving(echo, bus: Bus) -> None:
    garbage = _raw_query(bus, key("alpha", "echo"), b"\xc1 not msgpack")
    assert garbage.code == "bad_message" and "not valid msgpack" in garbage.message

    wrong_type = _raw_query(bus, key("alpha", "echo"), encode(Pose(x_mm=1.0, y_mm=2.0)))
    assert (wrong_type.code, wrong_type.field) == ("bad_message", "values")  # unknown fields are ignored
    assert "missing required field" in wrong_type.message

    nan = struct.pack("<2d", 1.0, math.nan)
    not_finite = msgpack.packb({"values": {"dtype": "float64", "shape": [2], "data": nan}})
    reply = _raw_query(bus, key("alpha", "echo"), not_finite)
    assert (reply.code, reply.field) == ("bad_message", "values")
    assert "values must be finite" in reply.message

    ok = bus.request(key("alpha", "echo"), EchoRequest(values=Array.of(np.ones(2)), text="still"), EchoReply)
    assert ok.text == "still" and echo.poll() is None
