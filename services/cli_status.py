"""``edgetrace status``: the local stacks ``edgetrace up`` runs, then every service live on the bus, by
rig, read from the liveliness tokens (``edgetrace/@v1/@alive/{rig}/{service}/{instance}``; rig ``-`` for
the model server, the router, tools).

With ``--connect`` only that bus is listed; else the local stacks, then the bus of EDGETRACE_ZENOH_CONNECT
(EDGETRACE_ZENOH_CONFIG for a secure bus) or of the one local stack running.
"""

from __future__ import annotations

import argparse
import os
import sys

from edgetrace.services.launcher.cli_status import running_stacks, stacks_table
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.keys import NO_RIG, AliveKey


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", metavar="ENDPOINT", help="router endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="how long to wait for the router, and for its answer")
    p.add_argument("--all", action="store_true",
                   help="also list stacks whose processes have all gone (stale state files)")


def run(args: argparse.Namespace) -> int:
    overrides: dict[str, object] = {"connect_timeout_s": args.timeout}
    if args.connect:
        overrides["connect"] = (args.connect,)
    else:
        found = running_stacks(args.all)
        print(stacks_table(found))
        live = [s for s in found if s.running()]
        if not os.environ.get("EDGETRACE_ZENOH_CONNECT") and not os.environ.get("EDGETRACE_ZENOH_CONFIG"):
            if len(live) != 1:
                return 0
            overrides["connect"] = (live[0].endpoint,)
        print()
    try:
        with Bus(BusConfig.from_env(**overrides), workers=1) as bus:
            tokens = bus.alive(timeout_s=args.timeout)
    except EdgetraceError as exc:
        print(f"edgetrace status: {exc}", file=sys.stderr)
        return 2
    print(format_status(tokens))
    return 0


def format_status(tokens: list[AliveKey]) -> str:
    """A table of the tokens, one row each: rig-less services first, then each rig's, by service; and a
    last line naming the rigs."""
    rows = sorted(tokens, key=lambda t: (t.rig is not None, t.rig or "", t.service, t.instance))
    cells = [("rig", "service", "instance")] + [(t.rig or NO_RIG, t.service, t.instance) for t in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(3)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in cells]
    rigs = sorted({t.rig for t in tokens if t.rig is not None})
    lines.append(f"{len(rigs)} rig{'s' if len(rigs) != 1 else ''}: {', '.join(rigs) if rigs else 'none'}"
                 f" ({len(tokens)} services live; rig {NO_RIG}: serves every rig)")
    return "\n".join(lines)
