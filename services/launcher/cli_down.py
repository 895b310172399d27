"""``edgetrace down [--name N | --port P]``: stop one stack ``edgetrace up`` started, in reverse order,
leaving nothing behind. With none named it stops the only running stack, or lists them and stops none."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from edgetrace.services.launcher.paths import check_name, state_file
from edgetrace.services.launcher.stack import STOP_TIMEOUT_S
from edgetrace.services.launcher.state import Recorded, StackState, pidfd_wait, stacks
from edgetrace.shared.errors import ConfigError, EdgetraceError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--name", default=None, help="the stack's name ('edgetrace status' lists them)")
    which.add_argument("--port", type=int, default=None, help="the stack whose router listens on PORT")
    which.add_argument("--state", type=Path, default=None, help="a state file written by 'edgetrace up'")
    parser.add_argument(
        "--timeout-s", type=float, default=STOP_TIMEOUT_S, help="time allowed to stop everything"
    )


def run(args: argparse.Namespace) -> int:
    try:
        path = _chosen(args)
    except EdgetraceError as exc:
        print(f"edgetrace down: {exc}", file=sys.stderr)
        return 2
    if path is None:
        return 0
    if not path.exists():
        print(f"no stack is running ({path} does not exist)")
        return 0
    try:
        state = StackState.load(path)
    except EdgetraceError as exc:
        print(f"edgetrace down: {exc}", file=sys.stderr)
        return 1
    return stop(state, path, args.timeout_s)


def _chosen(args: argparse.Namespace) -> Path | None:
    """The state file to stop: the one named, else the only running stack's (None: nothing to stop)."""
    if args.state is not None:
        return Path(args.state)
    if args.name is not None:
        return state_file(check_name(args.name))
    found = stacks()
    if args.port is not None:
        match = [path for path, state in found if state.port == args.port]
        return match[0] if match else state_file(str(args.port))
    running = [(path, state) for path, state in found if state.running()]
    for path, state in found:
        if not state.running():
            path.unlink(missing_ok=True)  # everything of it is gone already
    if not running:
        print("no stack is running")
        return None
    if len(running) > 1:
        listing = "\n".join(f"  {s.name}  {s.endpoint}  (launcher pid {s.launcher.pid})" for _, s in running)
        raise ConfigError(f"{len(running)} stacks are running; name one with --name NAME or --port PORT:\n"
                          f"{listing}", field="name")
    return running[0][0]


def stop(state: StackState, path: Path, timeout_s: float) -> int:
    """Stop the stack of ``state`` (its launcher first, which stops the rest), then remove ``path``."""
    deadline = time.monotonic() + timeout_s
    if state.launcher.running():
        # the launcher stops its own services in reverse order; give it the whole budget
        os.kill(state.launcher.pid, signal.SIGTERM)
        pidfd_wait(state.launcher.pid, timeout_s + 1.0)
    left = [p for p in reversed(state.processes) if p.running()]
    for i, proc in enumerate(left):
        _stop(proc, max(deadline - time.monotonic(), 0.5) / (len(left) - i))
    path.unlink(missing_ok=True)
    still = [p for p in state.processes if p.running()]
    if still:
        print(f"could not stop: {[(p.name, p.pid) for p in still]}", file=sys.stderr)
        return 1
    print(f"stopped stack {state.name!r} ({len(state.processes)} processes; logs in {state.log_dir})")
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
