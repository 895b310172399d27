"""Healthcheck of compose.yaml: exit 0 when the named service's liveliness token is on the bus, for this
container's rig (EDGETRACE_RIG, as the service itself reads it) unless the service is rig-less.

python -m edgetrace.services.launcher.health model
python -m edgetrace.services.launcher.health pins --rig irb120
"""

from __future__ import annotations

import argparse
import sys

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.keys import AliveKey, check_name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("service", help="liveliness name of the service (its compose service name)")
    parser.add_argument("--rig", default=None, help="the rig whose service to check (default EDGETRACE_RIG)")
    parser.add_argument("--timeout-s", type=float, default=3.0)
    args = parser.parse_args(argv)
    try:
        rig = check_name(args.rig, "--rig") if args.rig is not None else rig_name()
        with Bus(BusConfig.from_env(connect_timeout_s=args.timeout_s), workers=1) as bus:
            tokens = bus.alive(timeout_s=args.timeout_s)
    except EdgetraceError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    if not any(healthy(token, args.service, rig) for token in tokens):
        seen = sorted(f"{token.rig or '-'}/{token.service}" for token in tokens)
        print(f"unhealthy: no liveliness token for {args.service!r} on rig {rig!r} (alive: {seen})",
              file=sys.stderr)
        return 1
    return 0


def healthy(token: AliveKey, service: str, rig: str) -> bool:
    """Whether ``token`` is ``service`` on ``rig``, or ``service`` rig-less (it serves every rig)."""
    return token.service == service and token.rig in (None, rig)


if __name__ == "__main__":
    sys.exit(main())
