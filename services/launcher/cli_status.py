"""The stacks ``edgetrace up`` runs on this machine (one line each), from their state files: name, router
endpoint, profile, how many of their processes run, data and log folders (part of ``edgetrace status``)."""

from __future__ import annotations

from edgetrace.services.launcher.paths import stacks_dir
from edgetrace.services.launcher.state import StackState, stacks


def running_stacks(include_stale: bool = False) -> list[StackState]:
    return [s for _, s in stacks() if include_stale or s.running()]


def stacks_table(found: list[StackState]) -> str:
    """The stacks as a table, or a line saying none runs."""
    if not found:
        return f"no stack is running (no live state file in {stacks_dir()})"
    rows = [("NAME", "ROUTER", "PROFILE", "STATE", "DATA", "LOGS")]
    rows += [(s.name, s.endpoint, s.profile or "none", _state(s), s.data_dir or "-", s.log_dir)
             for s in found]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row[:-1], widths, strict=True)) + "  " + row[-1]
                     for row in rows)


def _state(state: StackState) -> str:
    """``up 5/5`` (processes running of those recorded), ``launcher gone, 3/5`` or ``stopped``."""
    alive = sum(p.running() for p in state.processes)
    total = len(state.processes)
    if state.launcher.running():
        return f"up {alive}/{total}"
    return f"launcher gone, {alive}/{total}" if alive else "stopped"
