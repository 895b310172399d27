"""Bench section "bus": a 2.3 KB request/reply (254 float64 taxels in an Array) through a real router,
beside the same handler called in-process (the baseline) and with msgpack encode/decode but no network.

    python -m edgetrace.services.bench_bus      # the echo server this section starts as a separate process
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from edgetrace.shared import keys
from edgetrace.shared.bench import Measurement, summarise, time_calls
from edgetrace.shared.bench_messages import TaxelsEcho
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.messages import Array, decode, encode
from edgetrace.shared.process import stop_all
from edgetrace.shared.rig_messages import N_TAXELS
from edgetrace.shared.router import free_port
from edgetrace.shared.service import run_service

SECTION = "bus"
SERVICE = "bench-echo"
REQUESTS = 2000
QUICK_REQUESTS = 200


def handle(req: TaxelsEcho) -> TaxelsEcho:
    """The served handler: decode-checked taxels back, negated (real work on every value, no copy-out)."""
    return TaxelsEcho(taxels=Array.of(-req.taxels.numpy()))


def run(quick: bool = False) -> list[Measurement]:
    """Median / p95 / p99 of the round trip through a router, and of the in-process baselines."""
    n = QUICK_REQUESTS if quick else REQUESTS
    req = TaxelsEcho(taxels=Array.of(np.random.default_rng(0).normal(size=N_TAXELS)))
    size = len(encode(req))
    direct = summarise(SECTION, "handler in-process", time_calls(lambda: handle(req), repeat=n, warmup=50))
    codec = summarise(
        SECTION,
        "handler in-process with msgpack encode+decode",
        time_calls(
            lambda: decode(encode(handle(decode(encode(req), TaxelsEcho))), TaxelsEcho), repeat=n, warmup=50
        ),
        baseline=direct,
    )
    routed = _through_router(req, n)
    note = f"{size} B request, {n} requests, client and server in separate processes"
    return [
        direct,
        codec,
        summarise(SECTION, "request/reply through router", routed, baseline=direct, note=note),
    ]


def _through_router(req: TaxelsEcho, n: int) -> np.ndarray:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {"EDGETRACE_ZENOH_CONNECT": endpoint, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    router = subprocess.Popen(
        [sys.executable, "-m", "edgetrace.shared.router", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    server = subprocess.Popen(
        [sys.executable, "-m", "edgetrace.services.bench_bus"],
        env={**os.environ, **env},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with Bus(BusConfig(connect=(endpoint,), connect_timeout_s=10.0)) as bus:
            bus.wait_alive([SERVICE], timeout_s=60.0)
            key = keys.bench("echo")
            expected = -req.taxels.numpy()
            reply = bus.request(key, req, TaxelsEcho)
            if not np.array_equal(reply.taxels.numpy(), expected):
                raise AssertionError("the echo server returned different taxels")
            return time_calls(lambda: bus.request(key, req, TaxelsEcho), repeat=n, warmup=50)
    finally:
        stop_all((server, router))


def main() -> None:
    def setup(bus: Bus) -> None:
        bus.serve(keys.bench("echo"), TaxelsEcho, handle)

    run_service(SERVICE, setup)


if __name__ == "__main__":
    main()
