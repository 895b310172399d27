"""``edgetrace down``: stop the stack ``edgetrace up`` started, in reverse order, leaving nothing behind."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from services.launcher.stack import STOP_TIMEOUT_S
from services.launcher.state import DEFAULT_STATE, Recorded, StackState, pidfd_wait
from shared.errors import EdgetraceError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--state", type=Path, default=DEFAULT_STATE, help="state file written by 'edgetrace up'"
    )
    parser.add_argument(
        "--timeout-s", type=float, default=STOP_TIMEOUT_S, help="time allowed to stop everything"
    )


def run(args: argparse.Namespace) -> int:
    if not args.state.exists():
        print(f"no stack is running ({args.state} does not exist)")
        return 0
    try:
        state = StackState.load(args.state)
    except EdgetraceError as exc:
        print(f"edgetrace down: {exc}", file=sys.stderr)
        return 1
    deadline = time.monotonic() + args.timeout_s
    if state.launcher.running():
        # the launcher stops its own services in reverse order; give it the whole budget
        os.kill(state.launcher.pid, signal.SIGTERM)
        pidfd_wait(state.launcher.pid, args.timeout_s + 1.0)
    left = [p for p in reversed(state.processes) if p.running()]
    for i, proc in enumerate(left):
        _stop(proc, max(deadline - time.monotonic(), 0.5) / (len(left) - i))
    args.state.unlink(missing_ok=True)
    still = [p for p in state.processes if p.running()]
    if still:
        print(f"could not stop: {[(p.name, p.pid) for p in still]}", file=sys.stderr)
        return 1
    print(f"stopped {len(state.processes)} processes (logs in {state.log_dir})")
    return 0


def _stop(proc: Recorded, timeout_s: float) -> None:
    """SIGTERM ``proc``'s process group, SIGKILL it if it is still there after ``timeout_s``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if not proc.running():
            return
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        if pidfd_wait(proc.pid, timeout_s):
            return
