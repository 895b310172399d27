"""``edgetrace schema``: regenerate docs/schema/*.json and the generated sections of docs/protocol.md from
the code (shared/protocol.py and the message types), or with ``--check`` list what is out of date."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgetrace.shared import schema
from edgetrace.shared.errors import EdgetraceError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=schema.SCHEMA_DIR, metavar="DIR",
                   help=f"folder of the JSON Schema files (default {schema.SCHEMA_DIR})")
    p.add_argument("--doc", type=Path, default=schema.DOC, metavar="FILE",
                   help=f"protocol document whose generated sections to refresh (default {schema.DOC})")
    p.add_argument("--no-doc", action="store_true", help="write only the schema files")
    p.add_argument("--check", action="store_true", help="change nothing; exit 1 if anything is out of date")


def run(args: argparse.Namespace) -> int:
    doc = None if args.no_doc else args.doc
    try:
        if args.check:
            problems = schema.stale(args.out, doc)
            for problem in problems:
                print(problem)
            if problems:
                print("run 'edgetrace schema' to regenerate", file=sys.stderr)
            return 1 if problems else 0
        for path in schema.write(args.out, doc):
            print(f"wrote {path}")
    except (EdgetraceError, OSError) as exc:
        print(f"edgetrace schema: {exc}", file=sys.stderr)
        return 2
    return 0
