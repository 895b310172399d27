"""A zenoh router in a Python process (zenohd is not on PyPI): what the local launcher and the tests run
in place of compose's eclipse/zenoh container. Listens on loopback unless told otherwise.

    python -m shared.router --listen tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket
import threading

from shared.bus import Bus, BusConfig
from shared.service import setup_logging

log = logging.getLogger(__name__)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (the router binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", action="append", default=None,
                        help="endpoint to listen on (repeatable); default tcp/127.0.0.1:7447")
    args = parser.parse_args(argv)
    setup_logging("router")
    listen = tuple(args.listen or ["tcp/127.0.0.1:7447"])
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    with Bus(BusConfig(mode="router", connect=(), listen=listen)) as bus:
        bus.announce("router")
        log.info("router listening on %s", ", ".join(listen))
        stop.wait()


if __name__ == "__main__":
    main()
