"""``edgetrace status``: the stacks ``edgetrace up`` runs on this machine (one line each), from their state
files: name, router endpoint, profile, how many of their processes run, data and log folders."""

from __future__ import annotations

import argparse

from services.launcher.paths import stacks_dir
from services.launcher.state import StackState, stacks


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--all", action="store_true",
                        help="also list stacks whose processes have all gone (stale state files)")


def run(args: argparse.Namespace) -> int:
    found = [(p, s) for p, s in stacks() if args.all or s.running()]
    if not found:
        print(f"no stack is running (no live state file in {stacks_dir()})")
        return 0
    rows = [("NAME", "ROUTER", "PROFILE", "STATE", "DATA", "LOGS")]
    rows += [(s.name, s.endpoint, s.profile or "none", _state(s), s.data_dir or "-", s.log_dir)
             for _, s in found]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row[:-1], widths, strict=True)) + "  " + row[-1])
    return 0


def _state(state: StackState) -> str:
    """``up 5/5`` (processes running of those recorded), ``launcher gone, 3/5`` or ``stopped``."""
    alive = sum(p.running() for p in state.processes)
    total = len(state.processes)
    if state.launcher.running():
        return f"up {alive}/{total}"
    return f"launcher gone, {alive}/{total}" if alive else "stopped"
