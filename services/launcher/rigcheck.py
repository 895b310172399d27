"""A one-shot check compose runs beside the stack: plain ``docker compose up`` starts no rig (the sim and
the arm bridge are in profiles), so say so plainly instead of leaving runs to find nothing to drive.

    python -m edgetrace.services.launcher.rigcheck [--wait-s 120]

It exits 0 once a sim or arm joins, 1 if none does.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.keys import AliveKey

RIG_SERVICES = ("sim", "arm")
NO_RIG = ("no rig joined the bus within {wait:g} s: plain 'docker compose up' starts none. Start the stack "
          "with 'docker compose --profile sim up' (simulated rig) or 'docker compose --profile rig up' (ABB "
          "arm + USB camera; if you did, see 'docker compose logs arm'). docs/compose.md has the commands.")

log = logging.getLogger("rigcheck")


def wait_for_rig(config: BusConfig, wait_s: float) -> str | None:
    """The first rig service (sim or arm) whose liveliness token appears within ``wait_s``, else None."""
    found: list[str] = []
    seen = threading.Event()

    def on_token(token: AliveKey, present: bool) -> None:
        if present and token.service in RIG_SERVICES:
            found.append(token.service)
            seen.set()

    with Bus(config, workers=1) as bus:
        bus.watch_alive(on_token)
        seen.wait(wait_s)
    return found[0] if found else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wait-s", type=float, default=120.0, help="how long to wait for a rig")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        service = wait_for_rig(BusConfig.from_env(connect_timeout_s=30.0), args.wait_s)
    except EdgetraceError as exc:
        log.error("cannot check for a rig: %s", exc)
        return 1
    if service is None:
        log.error(NO_RIG.format(wait=args.wait_s))
        return 1
    log.info("rig %r is up: the %s service joined the bus", rig_name(), service)
    return 0


if __name__ == "__main__":
    sys.exit(main())
