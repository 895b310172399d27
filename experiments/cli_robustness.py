"""``edgetrace robustness``: the policy on seeded draws of sensors and shapes it was never tuned on, at
paper-level pin noise and at twice that, every preset side by side; DIR/REPORT.md and DIR/results.json."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from edgetrace.experiments import reuse
from edgetrace.experiments import robustness as rb
from edgetrace.experiments.reuse import RunKey
from edgetrace.experiments.robustness import PAPER_NOISE_PX, PRESETS, Result
from edgetrace.shared.errors import ConfigError, EdgetraceError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--draws", type=int, default=60, metavar="N",
                   help=f"draws at paper-level pin noise ({PAPER_NOISE_PX:g} px; default 60)")
    p.add_argument("--noisy-draws", type=int, default=30, metavar="N",
                   help=f"further draws at twice that noise ({2 * PAPER_NOISE_PX:g} px; default 30)")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="trace each draw N times, each with its own noise seed (default 1)")
    p.add_argument("--presets", default=",".join(PRESETS), metavar="LIST",
                   help=f"comma-separated presets to compare (default {','.join(PRESETS)})")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes (default: one per core)")
    p.add_argument("--reuse", type=Path, action="append", metavar="RESULTS.json",
                   help="read back the runs of an earlier benchmark's results.json instead of tracing them "
                        "(those of the draws it has; the report says which runs were read back); repeat "
                        "it to join several, the later one's run standing where two hold the same")
    p.add_argument("--retrace", default="", metavar="LABELS",
                   help="with --reuse: comma-separated draw labels (d010_j1, d027_j2_s1) to trace afresh "
                        "all the same, the runs a change can reach")
    p.add_argument("--out", type=Path, default=Path("results/robustness"), metavar="DIR",
                   help="output directory (default results/robustness)")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    unknown = sorted(set(presets) - set(PRESETS))
    if unknown or not presets:
        print(f"edgetrace robustness: --presets must name some of {', '.join(PRESETS)}; got {args.presets!r}",
              file=sys.stderr)
        return 2
    if args.draws < 0 or args.noisy_draws < 0 or args.draws + args.noisy_draws == 0:
        print("edgetrace robustness: --draws and --noisy-draws must be >= 0, not both 0", file=sys.stderr)
        return 2
    if args.seeds < 1:
        print(f"edgetrace robustness: --seeds must be >= 1; got {args.seeds}", file=sys.stderr)
        return 2
    cases = (rb.draws(args.draws, PAPER_NOISE_PX, seeds=args.seeds)
             + rb.draws(args.noisy_draws, 2 * PAPER_NOISE_PX, seeds=args.seeds))
    try:
        kept = _kept(args, cases, presets)
    except EdgetraceError as exc:
        print(f"edgetrace robustness: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    with tqdm(total=len(cases) * len(presets) - len(kept), desc="robustness", unit="run",
              file=sys.stderr) as bar:
        def done(r: Result) -> None:
            bar.update()
            bar.set_postfix_str(f"{r.draw.label} {r.preset}: {'ok' if r.ok else 'FAILED'}")

        try:
            results = rb.run(cases, presets, args.out, max(1, args.jobs), done, kept)
        except EdgetraceError as exc:
            print(f"edgetrace robustness: {exc}", file=sys.stderr)
            return 2
    command = "edgetrace " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    path = rb.report(args.out, results, command)
    print(path.read_text().split("\n## The worst runs")[0])
    print(f"report: {path}  ({time.time() - started:.0f} s)")
    return 0



def _kept(args: argparse.Namespace, cases: list[rb.Draw], presets: list[str]) -> dict[RunKey, Result]:
    """The runs read back from ``--reuse`` (none without it); ConfigError for a bad file or label."""
    retrace = {label.strip() for label in args.retrace.split(",") if label.strip()}
    if args.reuse is None:
        if retrace:
            raise ConfigError("names runs to trace afresh, but no --reuse file to read the others from",
                              field="--retrace")
        return {}
    return reuse.kept(cases, presets, [reuse.load(path) for path in args.reuse], retrace)
