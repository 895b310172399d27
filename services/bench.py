"""``edgetrace bench [--only SECTION] [--out DIR]``: run the benchmark sections, print a table, write
DIR/bench.json. A section is a module with ``run(quick: bool = False) -> list[Measurement]``; one whose
module does not import yet is reported as missing, not fatal."""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import json
import os
import platform
import sys
import traceback
from pathlib import Path
from typing import Any

from edgetrace.shared.bench import Measurement, table

SECTIONS: dict[str, str] = {
    "bus": "edgetrace.services.bench_bus",
    "model": "edgetrace.services.model.bench",
    "sim": "edgetrace.sim.bench",
    "pins": "edgetrace.experiments.bench_pins",
}
DEFAULT_OUT = Path("results/bench")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--only",
        action="append",
        choices=sorted(SECTIONS),
        metavar="SECTION",
        help=f"run only this section (repeatable): {', '.join(SECTIONS)}",
    )
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="folder of bench.json (default: %(default)s)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer repetitions (a smoke run, not for figures)"
    )


def run(args: argparse.Namespace) -> int:
    names = args.only or list(SECTIONS)
    measurements: list[Measurement] = []
    missing: dict[str, str] = {}
    failed: dict[str, str] = {}
    for name in names:
        try:
            module = importlib.import_module(SECTIONS[name])
        except ImportError as exc:
            missing[name] = f"{SECTIONS[name]} does not import: {exc}"
            continue
        print(f"running section {name} ({SECTIONS[name]})...", file=sys.stderr, flush=True)
        try:
            measurements += module.run(quick=args.quick)
        except Exception as exc:
            failed[name] = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
    print(table(measurements))
    for name, why in {**missing, **failed}.items():
        print(f"{name}: {'missing' if name in missing else 'FAILED'} — {why}")
    path = write(args.out, measurements, missing, failed, quick=args.quick)
    print(f"wrote {path}")
    only_missing = bool(args.only) and any(n in missing for n in args.only)
    return 1 if failed or only_missing else 0


def write(
    out: Path,
    measurements: list[Measurement],
    missing: dict[str, str],
    failed: dict[str, str],
    *,
    quick: bool,
) -> Path:
    """DIR/bench.json: one entry per measurement, plus the machine and what was missing or failed."""
    out.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "quick": quick,
        "measurements": [m.as_dict() for m in measurements],
        "missing": missing,
        "failed": failed,
    }
    path = out / "bench.json"
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path
