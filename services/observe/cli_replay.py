"""``edgetrace replay FILE``: re-extract a recording's taxels from its frames and re-run its model offline,
printing how they compare with what the run recorded; ``--plot PNG`` redraws the run from the file."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from edgetrace.shared.errors import EdgetraceError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, metavar="FILE", help="an MCAP recording (edgetrace run --record)")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="also redraw the run's plot")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=os.environ.get("EDGETRACE_LOG_LEVEL", "WARNING").upper())
    from edgetrace.services.observe.recording import read
    from edgetrace.services.observe.redraw import plot_recording
    from edgetrace.services.observe.replay import replay

    try:
        rec = read(args.file)
        stimulus = rec.start.stimulus or "an unknown stimulus"
        print(f"{args.file}: run {rec.metadata.get('run_id', '?')} of {stimulus} on rig {rec.start.rig}, "
              f"{len(rec.taps)} taps, {len(rec.lines)} lines, {len(rec.edges)} edges, frames of "
              f"{len(rec.frames)} taps")
        print(replay(rec).summary())
        if args.plot is not None:
            print(f"plot: {plot_recording(args.file, args.plot)}")
    except EdgetraceError as exc:
        print(f"edgetrace replay: {exc}", file=sys.stderr)
        return 2
    return 0
