"""Healthcheck of compose.yaml: exit 0 when the named service's liveliness token is on the bus.

python -m services.launcher.health model
"""

from __future__ import annotations

import argparse
import sys

from shared.bus import Bus, BusConfig
from shared.errors import EdgetraceError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("service", help="liveliness name of the service (its compose service name)")
    parser.add_argument("--timeout-s", type=float, default=3.0)
    args = parser.parse_args(argv)
    try:
        with Bus(BusConfig.from_env(connect_timeout_s=args.timeout_s), workers=1) as bus:
            present = {token.service for token in bus.alive(timeout_s=args.timeout_s)}
    except EdgetraceError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    if args.service not in present:
        print(
            f"unhealthy: no liveliness token for {args.service!r} (alive: {sorted(present)})", file=sys.stderr
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
