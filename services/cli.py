"""The ``edgetrace`` command: one subcommand per module, imported only when used.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("services.launcher.cli_up", "start the local stack from compose.yaml (no Docker needed)"),
    "down": ("services.launcher.cli_down", "stop a local stack started by 'edgetrace up'"),
    "secure": ("services.launcher.secure", "make the certificates, passwords and configs of a secure bus"),
    "bench": ("services.bench", "run the benchmarks; write DIR/bench.json"),
    "model": ("services.model.cli", "query a model server: list, info, predict, export, import, reset"),
    "run": ("services.coordinator.cli_run", "trace one stimulus end to end"),
    "offline": ("experiments.cli_offline", "the paper's offline test (Table I)"),
    "paper": ("experiments.cli_paper", "every experiment of the paper beside its figures"),
    "view": ("services.observe.cli", "serve a rig's runs live in Foxglove and/or record them to MCAP"),
    "replay": ("services.observe.cli_replay", "re-extract a recording's taxels and re-run its model offline"),
    "schema": ("services.cli_schema", "regenerate docs/schema/*.json and docs/protocol.md's tables"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="edgetrace", description="Tactile contour following with an online GP-LVM."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    argv = sys.argv[1:] if argv is None else argv
    wanted = argv[0] if argv else None
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            importlib.import_module(module).add_arguments(p)
    args, _ = parser.parse_known_args(argv) if wanted not in COMMANDS else (parser.parse_args(argv), None)
    return int(importlib.import_module(COMMANDS[args.command][0]).run(args))


if __name__ == "__main__":
    sys.exit(main())
