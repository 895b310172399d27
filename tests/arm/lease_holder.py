"""A rig-lease holder for the tests, run as its own process: joins the router, declares its liveliness
token, acquires the rig's lease, prints the lease id, then holds it until stdin closes (or it is killed).

    python tests/arm/lease_holder.py RIG
"""

from __future__ import annotations

import sys

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.lease import holder_name, rig_lease


def main(rig: str) -> None:
    with Bus(BusConfig.from_env()) as bus:
        token = bus.announce("lease-holder")
        with rig_lease(bus, rig, holder_name("lease-holder"), token) as lease_id:
            sys.stdout.write(f"{lease_id}\n")
            sys.stdout.flush()
            sys.stdin.read()


if __name__ == "__main__":
    main(sys.argv[1])
