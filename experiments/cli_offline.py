"""``edgetrace offline``: the paper's Table I on the simulated rig, in process (no services needed)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from edgetrace.experiments.offline import Labels, OfflineRow, OfflineSettings, evaluate
from edgetrace.experiments.paper_targets import PAPER_TABLE_I
from edgetrace.shared.errors import EdgetraceError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stimulus", default="circle", help="stimulus whose start edge is tapped")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the simulated noise")
    p.add_argument("--labels", choices=list(Labels), default="known",
                   help="r labels of the training lines: known offsets (the paper's offline dataset, "
                        "default) or the dissimilarity minimum (as online)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="write DIR/offline.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    settings = OfflineSettings(stimulus=args.stimulus, seed=args.seed, labels=args.labels)
    total = len(settings.test_offsets_mm) * len(settings.test_angles_deg)
    try:
        with tqdm(total=total, desc="test taps", disable=args.no_progress, file=sys.stderr) as bar:
            rows = evaluate(settings, progress=bar.update)
    except EdgetraceError as exc:
        print(f"edgetrace offline: {exc}", file=sys.stderr)
        return 2
    print(format_rows(rows))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "offline.json").write_text(json.dumps([r.as_dict() for r in rows], indent=1) + "\n")
        print(f"written: {args.out / 'offline.json'}")
    return 0


def format_rows(rows: list[OfflineRow]) -> str:
    """Table I as markdown: ours beside the paper's (paper figures in brackets)."""
    head = ("| lines | r error mean (mm) | r SD | φ error mean | φ SD | anomalies r | anomalies φ |\n"
            "|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        ours = (f"{r.r_error_mean_mm:.2f}", f"{r.r_error_sd_mm:.2f}", f"{r.phi_error_mean:.2f}",
                f"{r.phi_error_sd:.2f}", str(r.anomalies_r), str(r.anomalies_phi))
        paper = PAPER_TABLE_I.get(r.lines)
        cells = [f"{o} ({p})" for o, p in zip(ours, paper, strict=True)] if paper else list(ours)
        lines.append(f"| {r.lines} | " + " | ".join(cells) + " |")
    if rows:
        lines.append(f"training lines labelled by: {rows[0].labels}; training angles: "
                     + "; ".join(f"{r.lines}: " + ", ".join(f"{a:g}°" for a in r.train_angles_deg)
                                 for r in rows))
    lines.append("(paper's figures in brackets; φ read through the least-squares affine map to angle/45°×2)")
    return "\n".join(lines)
