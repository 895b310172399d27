"""Bus messages a user reads first: an unanswered query says who may be missing, a session that cannot
open says so in one line with its endpoint and what to try, and the transport refuses a 52 MB message
before any queryable sees it (transport/link/rx/max_message_size)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from foundation.stack_services import EchoReply, EchoRequest

from edgetrace.shared.bus import TRANSPORT_MAX_BYTES, Bus, BusConfig
from edgetrace.shared.errors import BusError, NoResponder, RequestTimeout
from edgetrace.shared.messages import Array
from edgetrace.shared.router import free_port
from edgetrace.shared.sim_messages import SetStimulus

KEY = "edgetrace/@v1/test/chaos/echo"


def test_a_session_that_cannot_open_says_so_in_one_line_with_its_endpoint() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(BusError) as caught:
        Bus(BusConfig(connect=(endpoint,), connect_timeout_s=0.3))
    text = str(caught.value)
    assert "\n" not in text and " at /" not in text and "BusConfig(" not in text
    assert f"client to {endpoint}" in text and "EDGETRACE_ZENOH_CONNECT" in text


def test_the_transport_limit_is_in_every_session_config() -> None:
    conf = BusConfig(connect=("tcp/127.0.0.1:7447",)).zenoh_config()
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == TRANSPORT_MAX_BYTES
    assert TRANSPORT_MAX_BYTES < 52_000_000


@pytest.mark.integration
def test_an_unanswered_query_names_the_key_and_the_likely_causes(bus: Bus) -> None:
    with pytest.raises(NoResponder, match=r"nobody answered .*/test/chaos/nobody \(no service, or access "
                                          r"control refused it\)"):
        bus.request("edgetrace/@v1/test/chaos/nobody", SetStimulus(stimulus="circle"), EchoReply,
                    timeout_s=2.0)


@pytest.mark.integration
def test_a_52_mb_request_is_dropped_by_the_transport_and_the_link_survives(router, bus: Bus) -> None:
    seen: list[int] = []

    def echo(req: EchoRequest) -> EchoReply:
        seen.append(len(req.values.data))
        return EchoReply(values=Array.of(np.zeros(1)), text="", pid=0)

    with Bus(router.config) as server:
        server.serve(KEY, EchoRequest, echo, max_bytes=1 << 30)  # only the transport stands in the way
        small = EchoRequest(values=Array.of(np.zeros(4)))
        for _ in range(100):
            try:
                bus.request(KEY, small, EchoReply, timeout_s=1.0)
                break
            except NoResponder:
                continue
        seen.clear()
        with pytest.raises(RequestTimeout):
            bus.request(KEY, EchoRequest(values=Array.of(np.zeros(6_500_000))), EchoReply, timeout_s=3.0)
        assert seen == []
        bus.request(KEY, small, EchoReply, timeout_s=10.0)
    assert seen == [32]
