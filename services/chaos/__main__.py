"""``python -m edgetrace.services.chaos``: run the campaign, print its table, write REPORT.md and
results.json; exit 1 if anything was lost.

    python -m edgetrace.services.chaos --out results/chaos                 # the full campaign (make chaos)
    python -m edgetrace.services.chaos --per-target 20 --kills sim --model-kills 0 --flips 0 --no-served-files
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import asdict
from pathlib import Path

from edgetrace.services.chaos import campaign, report
from edgetrace.shared.service import one_blas_thread


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/chaos"), help="folder for the report")
    parser.add_argument("--per-target", type=int, default=500, help="mutants per fuzzed queryable")
    parser.add_argument("--seed", type=int, default=1, help="seed of every mutation and kill timing")
    parser.add_argument("--kills", default=",".join(campaign.RUN_VICTIMS),
                        help="services to kill -9 during a run, comma-separated ('' for none)")
    parser.add_argument("--model-kills", type=int, default=3, help="kills of the model server in add_line")
    parser.add_argument("--flips", type=int, default=200, help="random single-bit flips of a model file")
    parser.add_argument("--no-served-files", action="store_true",
                        help="skip serving every corrupted kind at once from a real model server")
    args = parser.parse_args(argv)
    one_blas_thread()
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    victims = tuple(v for v in args.kills.split(",") if v)
    unknown = sorted(set(victims) - set(campaign.RUN_VICTIMS))
    if unknown:
        parser.error(f"--kills: {unknown} are not services of the sim stack; choose from "
                     f"{list(campaign.RUN_VICTIMS)}")
    plan = campaign.Plan(per_target=args.per_target, seed=args.seed, run_kills=victims,
                         model_kills=args.model_kills, flips=args.flips,
                         files_in_process=not args.no_served_files)
    started = time.monotonic()
    rows = campaign.run(plan)
    command = "python -m edgetrace.services.chaos " + " ".join(argv if argv is not None else sys.argv[1:])
    report.write(rows, args.out, command.strip(), time.monotonic() - started, asdict(plan))
    print(report.detail(rows))
    print()
    print(report.summary(rows))
    print(f"\nreport: {args.out / 'REPORT.md'}")
    return 1 if report.failed(rows) else 0


if __name__ == "__main__":
    sys.exit(main())
