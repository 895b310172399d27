"""How a command reaches a stack: ``--connect ENDPOINT``, else the environment (EDGETRACE_ZENOH_CONNECT,
EDGETRACE_ZENOH_CONFIG), else this machine's default router port; a router that does not answer is
reported within CONNECT_TIMEOUT_S, in the command's words, with the endpoint and what to try."""

from __future__ import annotations

import argparse
import os

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import BusError, ConfigError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where ``make up`` / ``edgetrace up`` and compose put the router by default."""
CONNECT_TIMEOUT_S = 1.5
"""How long a command waits for the router (EDGETRACE_ZENOH_CONNECT_TIMEOUT_S changes it)."""
_TIMEOUT_VAR = "EDGETRACE_ZENOH_CONNECT_TIMEOUT_S"


def add_connect_to(p: argparse.ArgumentParser | argparse._ActionsContainer) -> None:
    """Add ``--connect ENDPOINT`` to a parser or a group of one."""
    p.add_argument("--connect", metavar="ENDPOINT",
                   help=f"the stack's router, e.g. {DEFAULT_ENDPOINT} (default: EDGETRACE_ZENOH_CONNECT, "
                        f"else {DEFAULT_ENDPOINT})")


def configured(args: argparse.Namespace) -> bool:
    """Whether the user named a router: ``--connect`` or the environment."""
    return bool(getattr(args, "connect", None) or os.environ.get("EDGETRACE_ZENOH_CONNECT")
                or os.environ.get("EDGETRACE_ZENOH_CONFIG"))


def bus_config(args: argparse.Namespace, timeout_s: float | None = None) -> BusConfig:
    """The bus configuration of the environment with ``--connect`` on top; ConfigError naming the flag or
    variable that is wrong."""
    overrides: dict[str, object] = {}
    if timeout_s is not None:
        overrides["connect_timeout_s"] = timeout_s
    elif _TIMEOUT_VAR not in os.environ:
        overrides["connect_timeout_s"] = CONNECT_TIMEOUT_S
    connect = getattr(args, "connect", None)
    if connect:
        overrides["connect"] = (connect,)
    try:
        return BusConfig.from_env(**overrides)
    except ConfigError as exc:
        where = "--connect" if connect else "EDGETRACE_ZENOH_*"
        raise ConfigError(f"{where}: {exc}") from None


def source(args: argparse.Namespace) -> str:
    """Where the endpoint came from, for messages."""
    if getattr(args, "connect", None):
        return "--connect"
    if os.environ.get("EDGETRACE_ZENOH_CONNECT"):
        return "EDGETRACE_ZENOH_CONNECT"
    if os.environ.get("EDGETRACE_ZENOH_CONFIG"):
        return f"EDGETRACE_ZENOH_CONFIG={os.environ['EDGETRACE_ZENOH_CONFIG']}"
    return "the default"


def endpoint(config: BusConfig) -> str:
    return ", ".join(config.connect) if config.connect else (
        f"the router of {config.config}" if config.config else DEFAULT_ENDPOINT)


def open_bus(config: BusConfig, where: str = "the default") -> Bus:
    """A session on the router of ``config``; a router that does not answer raises BusError saying the
    endpoint, how long was waited, and what to try (not zenoh's configuration dump)."""
    try:
        return Bus(config)
    except BusError as exc:
        raise BusError(dead_router(config, where, exc)) from None


def dead_router(config: BusConfig, where: str, exc: BaseException) -> str:
    cause = str(exc.__cause__ or exc).strip()
    cut = cause.rfind(" at /")
    reason = (cause[:cut] if cut > 0 else cause).rstrip(".")
    return (f"no zenoh router answers at {endpoint(config)} ({where}) within {config.connect_timeout_s:g} s "
            f"[{reason}]; is the stack up? Start one with 'make up' or 'edgetrace up' (or 'docker compose "
            f"--profile sim up'), or check the endpoint's host and port (--connect ENDPOINT)")
