"""``edgetrace view``: serve a rig's runs live in Foxglove and/or record each to MCAP; and the options of
``edgetrace run`` that do the same for its own run (``--view``, ``--record``)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

from edgetrace.services.observe.observer import FrameChoice, Observer
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import EdgetraceError

DEFAULT_PORT = 8765
RECORDING = "run.mcap"


RUN_JPEG = 75
"""``edgetrace run`` records frames as JPEG of this quality by default, ~13 kB a frame (raw noisy 320×320
frames barely compress losslessly: ~1 MB a tap of 14 frames); taxels re-extracted from them differ from
the lossless ones by ~0.05 px at most on the sim (the taxel noise is ~1 px). ``--jpeg 0`` records raw."""


def _frame_arguments(p: argparse.ArgumentParser, jpeg: int) -> None:
    p.add_argument("--frames-every", type=int, default=1, metavar="N",
                   help="record the camera frames of every N-th tap only (default 1: every tap)")
    p.add_argument("--jpeg", type=int, default=jpeg, metavar="Q",
                   help=f"frames as JPEG of quality Q (1-100), 0 = lossless raw images (default {jpeg})")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The observing options of ``edgetrace run``."""
    p.add_argument("--view", type=int, nargs="?", const=DEFAULT_PORT, default=None, metavar="PORT",
                   help=f"serve the run live over the Foxglove WebSocket protocol (port {DEFAULT_PORT})")
    p.add_argument("--record", type=Path, default=None, metavar="PATH",
                   help=f"record the run to this MCAP file (default: {RECORDING} in --out)")
    p.add_argument("--no-record", action="store_true", help="record nothing")
    _frame_arguments(p, RUN_JPEG)


@contextlib.contextmanager
def observing(bus: Bus, args: argparse.Namespace, out_dir: Path,
              rig: str | None = None) -> Iterator[Observer | None]:
    """An Observer of rig ``rig``'s run (default EDGETRACE_RIG) as ``edgetrace run``'s options ask (None
    if they ask for nothing); on leaving, waits for the recording to be closed."""
    record = None if args.no_record else (args.record or out_dir / RECORDING)
    if record is None and args.view is None:
        yield None
        return
    frames = FrameChoice(tap_stride=args.frames_every, jpeg_quality=args.jpeg)
    if record is not None:
        record.parent.mkdir(parents=True, exist_ok=True)
    with Observer(bus, rig or rig_name(), port=args.view, record=record, frames=frames) as observer:
        if args.view is not None:
            print(f"live view: open ws://localhost:{observer.port} in Foxglove "
                  "(layout: docs/foxglove/edgetrace.json)", file=sys.stderr)
        yield observer
        if record is not None:
            observer.wait_recorded(1, timeout_s=30.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT})")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default loopback)")
    p.add_argument("--no-serve", action="store_true", help="record only, serve nothing")
    p.add_argument("--record-dir", type=Path, default=None, metavar="DIR",
                   help="record every run to DIR/<run id>.mcap")
    _frame_arguments(p, 0)


def run(args: argparse.Namespace) -> int:
    """Serve (and record) until Ctrl-C or SIGTERM."""
    logging.basicConfig(level=os.environ.get("EDGETRACE_LOG_LEVEL", "INFO").upper())
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        frames = FrameChoice(tap_stride=args.frames_every, jpeg_quality=args.jpeg)
        port = None if args.no_serve else args.port
        if port is None and args.record_dir is None:
            raise EdgetraceError("--no-serve without --record-dir would do nothing")
        with Bus(BusConfig.from_env()) as bus, Observer(bus, rig_name(), port=port, host=args.host,
                                                        record_dir=args.record_dir, frames=frames) as obs:
            where = f"ws://{args.host}:{obs.port}" if obs.port else "no live server"
            print(f"edgetrace view: rig {obs.rig}, {where}; recording to {args.record_dir or 'nothing'}",
                  file=sys.stderr)
            stop.wait()
    except EdgetraceError as exc:
        print(f"edgetrace view: {exc}", file=sys.stderr)
        return 2
    return 0
