"""``edgetrace paper``: every experiment of the paper over K seeds; DIR/REPORT.md beside the paper's
figures, DIR/results.json, and every run's plot and record under DIR/runs/."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from experiments.paper import (
    CONFIGS,
    RunResult,
    load_offline,
    rescore,
    run_offline,
    run_online,
    write_report,
)
from services.coordinator.presets import DEFAULT_PRESET, PresetName
from shared.errors import EdgetraceError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=5, metavar="K", help="seeds per configuration (default 5)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--preset", choices=[str(p) for p in PresetName], default=str(DEFAULT_PRESET),
                   help="'paper' = the policy as published; 'improved' (default) = with the documented "
                        "departures")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes for the online runs (default: one per core)")
    p.add_argument("--skip-offline", action="store_true", help="leave out Table I")
    p.add_argument("--only", default=None, metavar="TEXT", help="only labels containing TEXT")
    p.add_argument("--report-only", action="store_true",
                   help="re-score the records already under DIR (and its Table I) and rewrite the report")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.seeds < 1:
        print("edgetrace paper: --seeds must be at least 1", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    configs = [c for c in CONFIGS if args.only is None or args.only in c.label]
    started = time.time()
    if args.report_only:
        results = rescore(args.out, args.seeds, configs)
        report = write_report(args.out, args.seeds, args.preset, load_offline(args.out), results,
                              "edgetrace paper --report-only")
        print(report.read_text())
        return 0
    try:
        offline = {} if args.skip_offline else run_offline(args.seeds)
        with tqdm(total=len(configs) * args.seeds, desc="online runs", unit="run", file=sys.stderr) as bar:
            def done(r: RunResult) -> None:
                bar.update()
                bar.set_postfix_str(f"{r.label} s{r.seed}: {'ok' if r.metrics['completed'] else 'FAILED'}")

            results = run_online(args.seeds, args.preset, args.out, max(1, args.jobs), configs, done)
    except EdgetraceError as exc:
        print(f"edgetrace paper: {exc}", file=sys.stderr)
        return 2
    command = "edgetrace " + " ".join(shlex.quote(a) for a in sys.argv[1:]) or "paper"
    report = write_report(args.out, args.seeds, args.preset, offline, results, command)
    print(report.read_text())
    print(f"report: {report}  ({time.time() - started:.0f} s)")
    return 0 if all(r.metrics["completed"] for r in results) else 1
