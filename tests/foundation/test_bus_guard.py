"""The bus's guards on a real router: side-effecting queryables act only on an explicit request to their
exact key, payloads are bounded before decoding, and the work each queryable holds at once is bounded."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest

from edgetrace.shared import keys
from edgetrace.shared.bus import DEFAULT_MAX_BYTES, TRANSPORT_MAX_BYTES, Bus
from edgetrace.shared.errors import MessageError, RemoteError
from edgetrace.shared.messages import Array, ErrorReply, decode, encode
from edgetrace.shared.model_messages import (
    ADD_LINE_MAX_BYTES,
    MAX_BATCH_TAPS,
    MAX_LINE_TAPS,
    MAX_MODEL_TAPS,
    AddLineRequest,
    PredictBatchRequest,
)
from edgetrace.shared.rig_messages import N_TAXELS, Empty, StopRequest

pytestmark = pytest.mark.integration


def _key(*parts: str) -> str:
    return "/".join((keys.PREFIX, "test", "guard", *parts))


class Calls:
    """Records the requests a handler was called with; ``hold`` makes handlers block until released."""

    def __init__(self) -> None:
        self.seen: list[object] = []
        self.entered = threading.Condition()
        self.hold = threading.Event()
        self.hold.set()

    def __call__(self, *args: object) -> Empty:
        with self.entered:
            self.seen.append(args[-1] if len(args) == 1 else args)
            self.entered.notify_all()
        self.hold.wait(timeout=30.0)
        return Empty()

    def wait_for(self, count: int) -> None:
        with self.entered:
            assert self.entered.wait_for(lambda: len(self.seen) >= count, timeout=30.0)


@pytest.fixture
def server(router) -> Iterator[Bus]:
    """A second session on the router that declares the queryables under test."""
    with Bus(router.config) as b:
        yield b


def _ready(server: Bus, bus: Bus) -> None:
    """Wait until what ``server`` declared has reached the router: its liveliness token, declared after
    them on the same session, is seen by ``bus`` (a query sent before would find nobody)."""
    server.announce("guard")
    bus.wait_alive(["guard"], timeout_s=30.0)


def _replies(bus: Bus, key_expr: str, payload: bytes | None = None) -> list[tuple[str, bytes, bool]]:
    """Every reply to one raw query: (key or '', payload, ok)."""
    out = []
    for r in bus.session.get(key_expr, payload=payload, timeout=10.0):
        if r.ok is not None:
            out.append((str(r.ok.key_expr), r.ok.payload.to_bytes(), True))
        else:
            out.append(("", r.err.payload.to_bytes(), False))
    return out


def _refusal(bus: Bus, key_expr: str, payload: bytes | None = None) -> ErrorReply:
    replies = _replies(bus, key_expr, payload)
    assert len(replies) == 1 and not replies[0][2], f"expected one error reply, got {replies}"
    return decode(replies[0][1], ErrorReply)


def test_a_side_effect_acts_only_on_an_explicit_request_to_its_exact_key(server: Bus, bus: Bus) -> None:
    calls = Calls()
    server.serve(_key("stop"), StopRequest, calls, side_effect=True)
    _ready(server, bus)
    for wildcard in (_key("**"), _key("*"), f"{keys.PREFIX}/**", _key("st$*")):
        for payload in (None, encode(StopRequest())):
            err = _refusal(bus, wildcard, payload)
            assert (err.code, err.field) == ("bad_message", "key"), wildcard
            assert "send an explicit request to the exact key" in err.message and wildcard in err.message
    err = _refusal(bus, _key("stop"))
    assert (err.code, err.field) == ("bad_message", "payload") and "carried no payload" in err.message
    err = _refusal(bus, _key("stop"), b"\xc1")
    assert err.code == "bad_message" and "not valid msgpack" in err.message
    assert calls.seen == []
    bus.request(_key("stop"), StopRequest(reason="test"), Empty)
    [ok] = _replies(bus, _key("stop"), encode(Empty()))
    assert ok[2] and [c.reason for c in calls.seen] == ["test", ""]  # type: ignore[attr-defined]


def test_a_read_only_queryable_answers_a_wildcard_with_the_default_request_on_its_own_key(
        server: Bus, bus: Bus) -> None:
    calls = Calls()
    server.serve(_key("pose"), Empty, calls)
    server.serve(_key("needs"), AddLineRequest, calls)
    _ready(server, bus)
    replies = _replies(bus, _key("**"))
    answered = {key for key, _, ok in replies if ok}
    assert answered == {_key("pose")} and calls.seen == [Empty()]
    [needs] = [decode(p, ErrorReply) for _, p, ok in replies if not ok]
    assert needs.code == "bad_message" and needs.field == "taxels"


def test_a_keyed_side_effect_must_name_one_key(server: Bus, bus: Bus) -> None:
    calls = Calls()
    server.serve_keyed(_key("*", "reset"), Empty, calls, side_effect=True)
    _ready(server, bus)
    for query in (_key("*", "reset"), _key("**"), _key("m$*", "reset")):
        err = _refusal(bus, query, encode(Empty()))
        assert (err.code, err.field) == ("bad_message", "key") and "no wildcard" in err.message
    assert calls.seen == []
    [(replied_on, _, ok)] = _replies(bus, _key("one", "reset"), encode(Empty()))
    assert ok and replied_on == _key("one", "reset")
    assert calls.seen == [(_key("one", "reset"), Empty())]


def test_an_oversized_payload_is_refused_on_its_length_before_decoding(server: Bus, bus: Bus) -> None:
    calls = Calls()
    server.serve(_key("small"), Empty, calls, max_bytes=1000)
    server.serve(_key("default"), Empty, calls)
    _ready(server, bus)
    junk = b"\xc1" * 1001  # not msgpack at all: an error about decoding would mean it was decoded
    err = _refusal(bus, _key("small"), junk)
    assert (err.code, err.field) == ("bad_message", "payload")
    assert "1001 bytes" in err.message and "limit is 1000 bytes" in err.message
    err = _refusal(bus, _key("default"), b"\xc1" * (DEFAULT_MAX_BYTES + 1))
    assert err.field == "payload" and f"limit is {DEFAULT_MAX_BYTES} bytes" in err.message
    assert calls.seen == []


def test_a_line_of_25800_taps_is_refused_by_its_size_and_201_taps_by_its_shape(server: Bus, bus: Bus) -> None:
    calls = Calls()
    server.serve(_key("add_line"), AddLineRequest, calls, side_effect=True, max_bytes=ADD_LINE_MAX_BYTES)
    _ready(server, bus)
    huge = b"\x00" * (25_800 * N_TAXELS * 8)  # the size of the line that took the server to 21.9 GB
    assert len(huge) > TRANSPORT_MAX_BYTES
    # the transport drops it (TRANSPORT_MAX_BYTES); a payload within that limit is refused by its length
    assert not [ok for _key_expr, _payload, ok in _replies(bus, _key("add_line"), huge) if ok]
    over = b"\x00" * (ADD_LINE_MAX_BYTES + 1)
    err = _refusal(bus, _key("add_line"), over)
    assert err.field == "payload" and f"limit is {ADD_LINE_MAX_BYTES} bytes" in err.message
    k = MAX_LINE_TAPS + 1
    payload = msgspec.msgpack.encode({"v": 1, "taxels": Array.of(np.zeros((k, N_TAXELS))),
                                      "positions_mm": Array.of(np.arange(k, dtype=float))})
    assert len(payload) <= ADD_LINE_MAX_BYTES
    err = _refusal(bus, _key("add_line"), payload)
    assert err.field == "taxels" and f"at most {MAX_LINE_TAPS} rows; got {k}" in err.message
    assert calls.seen == []


def test_array_rows_are_capped_in_the_messages() -> None:
    ok = AddLineRequest(taxels=Array.of(np.zeros((MAX_LINE_TAPS, N_TAXELS))),
                        positions_mm=Array.of(np.arange(MAX_LINE_TAPS, dtype=float)))
    assert len(encode(ok)) <= ADD_LINE_MAX_BYTES
    with pytest.raises(ValueError, match=f"taxels must have at most {MAX_BATCH_TAPS} rows"):
        PredictBatchRequest(taxels=Array.of(np.zeros((MAX_BATCH_TAPS + 1, N_TAXELS))))
    with pytest.raises(MessageError) as big:
        decode(b"\x80" * 11, Empty, max_bytes=10)
    assert big.value.field == "payload" and "11 bytes" in big.value.message
    assert MAX_LINE_TAPS < MAX_MODEL_TAPS


def test_a_queryable_beyond_its_concurrency_is_busy_at_once_and_frees_its_slots(
        server: Bus, bus: Bus) -> None:
    calls = Calls()
    calls.hold.clear()
    server.serve(_key("slow"), Empty, calls, concurrency=2)
    _ready(server, bus)
    held = [threading.Thread(target=bus.request, args=(_key("slow"), Empty(), Empty),
                             kwargs={"timeout_s": 30}) for _ in range(2)]
    for t in held:
        t.start()
    calls.wait_for(2)
    with pytest.raises(RemoteError) as busy:
        bus.request(_key("slow"), Empty(), Empty, timeout_s=30)
    assert busy.value.code == "conflict" and "busy: 2 requests are already in progress" in busy.value.message
    calls.hold.set()
    for t in held:
        t.join(timeout=30)
    bus.request(_key("slow"), Empty(), Empty, timeout_s=30)
    assert len(calls.seen) == 3


def test_waits_on_their_own_pool_leave_the_shared_workers_free(router, bus: Bus) -> None:
    waiting, quick = Calls(), Calls()
    waiting.hold.clear()
    with Bus(router.config, workers=1) as server:
        server.serve(_key("wait"), Empty, waiting, pool=3)
        server.serve(_key("quick"), Empty, quick)
        _ready(server, bus)
        held = [threading.Thread(target=_replies, args=(bus, _key("wait"), encode(Empty())))
                for _ in range(3)]
        for t in held:
            t.start()
        waiting.wait_for(3)
        bus.request(_key("quick"), Empty(), Empty, timeout_s=10)
        assert len(quick.seen) == 1
        waiting.hold.set()
        for t in held:
            t.join(timeout=30)


def test_a_subscription_drops_oversized_samples_before_decoding(server: Bus, bus: Bus) -> None:
    got: list[int] = []
    arrived = threading.Event()

    def on_sample(_key: str, msg: StopRequest) -> None:
        got.append(len(msg.reason))
        arrived.set()

    server.subscribe(_key("events"), StopRequest, on_sample, max_bytes=100)
    _ready(server, bus)
    put = bus.publisher(_key("events"))
    put(StopRequest(reason="x" * 200))
    put(StopRequest(reason="ok"))
    assert arrived.wait(timeout=10.0)
    assert got == [2]
