"""Process scaffolding for a service: logging, one BLAS thread, signals, liveliness, clean close.

    def main() -> None:
        run_service("model", setup)   # setup(bus) declares queryables, returns a closer or None

SIGTERM and SIGINT set a stop event; the service's closer runs, then the session closes, so a
service exits well within a second of being asked to.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

from edgetrace.shared.bus import Bus, BusConfig, alive_key, default_instance

log = logging.getLogger(__name__)

_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Small GP solves are 4-10x slower with two BLAS threads; services use one."""
    for var in _ONE_THREAD:
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def setup_logging(service: str) -> None:
    level = os.environ.get("EDGETRACE_LOG_LEVEL", "INFO").upper()
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format=f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s",
    )


def instance_name() -> str:
    """This process's instance name in its liveliness token (EDGETRACE_INSTANCE, or host and pid)."""
    return os.environ.get("EDGETRACE_INSTANCE") or default_instance()


def token_key(service: str) -> str:
    """The liveliness key ``run_service`` announces for ``service`` in this process: under EDGETRACE_RIG
    for a rig service (edgetrace.shared.keys.RIG_SERVICES), rig-less for the others."""
    return alive_key(service, instance_name())


def run_service(
    service: str,
    setup: Callable[[Bus], Callable[[], Any] | None],
    *,
    config: BusConfig | None = None,
    stop: threading.Event | None = None,
) -> None:
    """Open the bus, let ``setup`` declare the service, announce it, and serve until SIGTERM/SIGINT."""
    setup_logging(service)
    one_blas_thread()
    stop = stop or threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if config is None:
        # services wait for the router however long it takes, unless told otherwise
        waits = "EDGETRACE_ZENOH_CONNECT_TIMEOUT_S" in os.environ
        config = BusConfig.from_env() if waits else BusConfig.from_env(connect_timeout_s=-1.0)
    with Bus(config) as bus:
        closer = None
        try:
            closer = setup(bus)
            token = bus.announce(service, instance_name())  # the key token_key(service) gives
            log.info("%s ready (%s)", service, token)
            stop.wait()
        finally:
            log.info("%s stopping", service)
            if closer is not None:
                closer()
