"""A zenoh router in a Python process (zenohd is not on PyPI): what the local launcher and the tests run
in place of compose's eclipse/zenoh container. Listens on loopback unless told otherwise.

    python -m edgetrace.shared.router --listen tcp/127.0.0.1:7447
    python -m edgetrace.shared.router --config DIR/router/router.json5 --listen tls/127.0.0.1:7447

``--config`` is a zenoh configuration file (TLS, user/password, access control; see deploy/zenoh/);
``--listen`` overrides its listen endpoints.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import socket
import sys
import threading
from pathlib import Path

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.service import setup_logging

log = logging.getLogger(__name__)
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (the router binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def router_config(listen: list[str] | None, config: Path | None) -> BusConfig:
    """Router mode; ``listen`` wins over the file's endpoints; with neither, loopback only."""
    if config is None:
        return BusConfig(mode="router", connect=(), listen=tuple(listen or [DEFAULT_LISTEN]))
    return BusConfig(mode="router", listen=tuple(listen) if listen else None, config=config)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--listen", action="append", default=None,
                        help=f"endpoint to listen on (repeatable); default {DEFAULT_LISTEN} or the config's")
    parser.add_argument("--config", type=Path, default=None, help="zenoh configuration file (JSON5)")
    args = parser.parse_args(argv)
    setup_logging("router")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    config = router_config(args.listen, args.config)
    try:
        endpoints = json.loads(config.zenoh_config().get_json("listen/endpoints"))
        bus = Bus(config)
    except EdgetraceError as exc:
        log.error("router cannot start: %s", exc)
        return 2
    with bus:
        bus.announce("router")
        log.info("router listening on %s (config %s)", ", ".join(endpoints), args.config or "none")
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
