"""``edgetrace paper``: every experiment of the paper over K seeds; DIR/REPORT.md beside the paper's
figures, DIR/results.json, and every run's plot and record under DIR/runs/.

Resumable: the same command again keeps every run (and Table I seed) already finished under DIR and does
the rest; ``--fresh`` does them all again. ``--report-only`` writes the report from what is there, naming
what is missing."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from edgetrace.experiments.paper import (
    CONFIGS,
    Config,
    RunResult,
    load_offline,
    rescore,
    run_offline,
    run_online,
    saved_results,
    write_report,
)
from edgetrace.services.coordinator.presets import DEFAULT_PRESET, PresetName
from edgetrace.shared.errors import EdgetraceError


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
    p.add_argument("--fresh", action="store_true",
                   help="run everything again, ignoring the runs already finished under DIR")
    p.add_argument("--report-only", action="store_true",
                   help="re-score the records already under DIR (and its Table I) and rewrite the report; "
                        "runs not finished yet are named at the top of the report")


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        print("edgetrace paper: --seeds must be at least 1", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"edgetrace paper: --jobs must be at least 1; got {args.jobs}", file=sys.stderr)
        return 2
    configs = [c for c in CONFIGS if args.only is None or args.only in c.label]
    if not configs:
        print(f"edgetrace paper: --only {args.only!r} matches no configuration; labels: "
              f"{', '.join(c.label for c in CONFIGS)}", file=sys.stderr)
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"edgetrace paper: cannot create --out {args.out}: {exc}", file=sys.stderr)
        return 2
    if args.report_only:
        return _report_only(args, configs)
    return _run_all(args, configs)


def _report_only(args: argparse.Namespace, configs: list[Config]) -> int:
    results, missing = rescore(args.out, args.seeds, configs)
    report = write_report(args.out, args.seeds, args.preset, load_offline(args.out), results,
                          "edgetrace paper --report-only", missing)
    print(report.read_text())
    if missing:
        print(f"edgetrace paper: the report is incomplete: {len(missing)} of {len(missing) + len(results)} "
              f"runs have no finished record under {args.out / 'runs'}; run 'edgetrace paper --out "
              f"{args.out}' to do them", file=sys.stderr)
    return 0


def _run_all(args: argparse.Namespace, configs: list[Config]) -> int:
    from tqdm import tqdm

    started = time.time()
    saved = {} if args.fresh else saved_results(args.out, args.seeds, args.preset, configs)
    total = len(configs) * args.seeds
    if saved:
        print(f"resuming: {len(saved)} of {total} runs already finished under {args.out / 'runs'} are kept "
              "(--fresh runs them again)", file=sys.stderr)
    try:
        offline = {} if args.skip_offline else _offline(args, tqdm)
        with tqdm(total=total, initial=len(saved), desc="online runs", unit="run", file=sys.stderr,
                  dynamic_ncols=True) as bar:
            def done(r: RunResult) -> None:
                bar.update()
                bar.set_postfix_str(f"last {r.label} s{r.seed}: {_verdict(r.metrics)}")
                bar.write(f"  {r.label} seed {r.seed}: {_verdict(r.metrics)}", file=sys.stderr)

            results = run_online(args.seeds, args.preset, args.out, args.jobs, configs, done, saved)
    except EdgetraceError as exc:
        print(f"edgetrace paper: {exc}", file=sys.stderr)
        return 2
    command = "edgetrace " + " ".join(shlex.quote(a) for a in sys.argv[1:]) or "paper"
    report = write_report(args.out, args.seeds, args.preset, offline, results, command)
    print(report.read_text())
    print(f"report: {report}  ({time.time() - started:.0f} s)")
    return 0 if all(r.metrics["completed"] for r in results) else 1


def _offline(args: argparse.Namespace, tqdm: Any) -> dict[int, Any]:
    """Table I per seed, with a bar; seeds finished by an earlier run are kept unless --fresh."""
    if args.fresh:
        (args.out / "offline.json").unlink(missing_ok=True)
    with tqdm(total=args.seeds, desc="Table I seeds", unit="seed", file=sys.stderr) as bar:
        return run_offline(args.seeds, out_root=args.out, done=lambda _seed: bar.update())


def _verdict(m: dict[str, Any]) -> str:
    """One run's result in a few words: tracked with its error, or how it ended."""
    err = m.get("mean_error_mm")
    figures = f"{err:.2f} mm mean error, {m.get('taps_total')} taps" if err is not None else \
        f"{m.get('taps_total')} taps"
    if m.get("tracked"):
        return f"tracked, {figures}"
    if m.get("completed"):
        return f"completed but off the edge (worst {m.get('max_error_mm') or 0:.1f} mm), {figures}"
    return f"FAILED ({m.get('reason')}), {figures}"
