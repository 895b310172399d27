"""``edgetrace up [--profile sim] [--port 7447] [--name N]``: compose.yaml's services as local processes
until Ctrl-C or ``edgetrace down``; one state file per stack, so stacks on other ports run side by side."""

from __future__ import annotations

import argparse
import datetime as dt
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from edgetrace.services.launcher.compose import DEFAULT_FILE
from edgetrace.services.launcher.paths import DEFAULT_PORT, check_name, state_file
from edgetrace.services.launcher.restart import RestartPolicy
from edgetrace.services.launcher.stack import LocalStack
from edgetrace.services.launcher.state import StackState, record
from edgetrace.shared.errors import ConfigError, EdgetraceError

NO_RIG = ("note: no --profile, so no rig is started (no sim, no arm): runs will find nothing to drive; "
          "use --profile sim (simulated) or --profile rig (ABB arm + camera)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile",
        default=None,
        help="compose profile to start besides the services without one: sim or rig (none: no rig)",
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help="the router's loopback port, where clients connect (default: %(default)s)")
    parser.add_argument("--name", default=None,
                        help="name of this stack, for 'edgetrace down --name' (default: its port); a named "
                             "stack keeps its volumes in .edgetrace/volumes-NAME/")
    parser.add_argument("--file", type=Path, default=DEFAULT_FILE, help="compose file (default: %(default)s)")
    parser.add_argument(
        "--logs", type=Path, default=None, help="log folder (default: runs/stack-<timestamp>/)"
    )
    parser.add_argument(
        "--data",
        type=Path,
        default=None,
        help="where named volumes live locally (default: .edgetrace/volumes/, or volumes-NAME/ with --name)",
    )
    parser.add_argument("--state", type=Path, default=None,
                        help="state file for 'edgetrace down' (default: .edgetrace/stacks/NAME.json)")
    parser.add_argument("--timeout-s", type=float, default=120.0, help="how long to wait for every service")
    parser.add_argument(
        "--max-restarts",
        type=int,
        default=RestartPolicy.max_restarts,
        help="restart a service that dies at most this many times a minute, then stop the stack "
        "(0: stop the stack at the first death; default %(default)s)",
    )
    parser.add_argument(
        "--secure",
        type=Path,
        default=os.environ.get("EDGETRACE_SECURE_DIR") or None,
        metavar="DIR",
        help="run the bus with TLS, passwords and access control from 'edgetrace secure init DIR' "
        "(default: $EDGETRACE_SECURE_DIR, else plain tcp on loopback)",
    )


def run(args: argparse.Namespace) -> int:
    stop = threading.Event()
    _interrupt_on_term()
    try:
        policy = RestartPolicy(max_restarts=args.max_restarts)
        name = check_name(args.name) if args.name is not None else str(args.port)
        args.state = args.state or state_file(name)
        _refuse_a_running_namesake(args.state, name)
        stack = LocalStack(args.profile, args.file, args.logs, data_dir=args.data, timeout_s=args.timeout_s,
                           secure_dir=args.secure, port=args.port, name=args.name)
    except EdgetraceError as exc:
        print(f"edgetrace up: {exc}", file=sys.stderr)
        return 2
    if args.profile is None:
        print(NO_RIG, file=sys.stderr, flush=True)
    try:
        stack.start()
    except KeyboardInterrupt:
        print("interrupted; stopped everything", file=sys.stderr)
        return 130
    except ConfigError as exc:
        print(f"edgetrace up: {exc}", file=sys.stderr)
        return 2
    except EdgetraceError as exc:
        print(f"edgetrace up failed: {exc}", file=sys.stderr)
        return 1
    try:
        _save_state(stack, args.state, name)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        print(stack.table(), flush=True)
        print(f"ready; clients connect with EDGETRACE_ZENOH_CONNECT={stack.endpoint} (or --connect); "
              f"Ctrl-C or 'edgetrace down --name {name}' stops the stack", flush=True)
        say = _teller(stack)
        dead = stack.supervise(stop, policy, say, on_restart=lambda _: _resave(stack, args.state, name, say))
        for proc in dead:
            print(f"service died: {proc.report()}", file=sys.stderr, flush=True)
            why = (f"died again after {policy.recent(proc.restarts, time.monotonic())} restarts within "
                   f"{policy.window_s:g} s" if policy.max_restarts else "died (restarts are off)")
            print(f"{proc.name} {why}; stopping the stack", file=sys.stderr)
        return 1 if dead else 0
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)  # stopping must not be cut short by a second Ctrl-C
        stack.stop()
        args.state.unlink(missing_ok=True)
        print("stack stopped", flush=True)


def _teller(stack: LocalStack) -> Callable[[str], None]:
    """Tell what the supervisor did: on stderr, and in ``launcher.log`` beside the services' logs."""
    assert stack.log_dir is not None
    path = stack.log_dir / "launcher.log"

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)
        with path.open("a") as out:
            out.write(f"{dt.datetime.now().isoformat(timespec='seconds')} {text}\n")

    return say


def _refuse_a_running_namesake(path: Path, name: str) -> None:
    """A second stack under a running one's name would hide it from 'edgetrace down'."""
    if not path.exists():
        return
    try:
        state = StackState.load(path)
    except ConfigError:
        return  # unreadable: replaced by this stack's
    if state.running():
        raise ConfigError(f"a stack named {name!r} is already running (launcher pid {state.launcher.pid}, "
                          f"router {state.endpoint}); stop it with 'edgetrace down --name {name}' or start "
                          "this one with another --name / --port", field="name")


def _resave(stack: LocalStack, path: Path, name: str, say: Callable[[str], None]) -> None:
    """Record the new pids for 'edgetrace down'; a process that already died again is caught next round."""
    try:
        _save_state(stack, path, name)
    except EdgetraceError as exc:
        say(f"could not update {path} yet: {exc}")


def _interrupt_on_term() -> None:
    """While starting, SIGTERM behaves like Ctrl-C, so the half-started stack is stopped."""

    def handler(*_: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _save_state(stack: LocalStack, path: Path, name: str) -> None:
    StackState(
        launcher=record("launcher", os.getpid()),
        endpoint=stack.endpoint,
        log_dir=str(stack.log_dir),
        processes=[record(p.name, p.pid) for p in stack.processes],
        name=name,
        data_dir=str(stack.data_dir.resolve()),
        profile=stack.profile,
    ).save(path)
