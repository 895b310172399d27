"""The ``edgetrace`` command: one subcommand per module, imported only when used.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``. A bad flag is one
line on stderr (``edgetrace run: --seed: ...; see 'edgetrace run --help'``), exit code 2, no usage dump.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

import edgetrace

COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("edgetrace.services.launcher.cli_up",
           "start the local stack from compose.yaml (no Docker needed)"),
    "down": ("edgetrace.services.launcher.cli_down", "stop a local stack started by 'edgetrace up'"),
    "secure": ("edgetrace.services.launcher.secure",
               "make the certificates, passwords and configs of a secure bus"),
    "bench": ("edgetrace.services.bench", "run the benchmarks; write DIR/bench.json"),
    "model": ("edgetrace.services.model.cli",
              "query a model server: list, info, predict, export, import, reset"),
    "run": ("edgetrace.services.coordinator.cli_run", "trace one contour on a stack's rig, end to end"),
    "offline": ("edgetrace.experiments.cli_offline", "the paper's offline test (Table I)"),
    "paper": ("edgetrace.experiments.cli_paper", "every experiment of the paper beside its figures"),
    "robustness": ("edgetrace.experiments.cli_robustness",
                   "the policy on random sensors and shapes, both presets"),
    "view": ("edgetrace.services.observe.cli",
             "serve a rig's runs live in Foxglove and/or record them to MCAP"),
    "replay": ("edgetrace.services.observe.cli_replay",
               "re-extract a recording's taxels and re-run its model offline"),
    "schema": ("edgetrace.services.cli_schema",
               "regenerate docs/schema/*.json and docs/protocol.md's tables"),
    "status": ("edgetrace.services.cli_status",
               "list the local stacks, and every service live on the bus by rig"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line naming the command, without the usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message}; see '{self.prog} --help'\n")


def version() -> str:
    """The package's own version (edgetrace.__version__, which pyproject.toml reads too): right in a
    checkout on PYTHONPATH as well as installed."""
    return edgetrace.__version__


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="edgetrace", description="Tactile contour following with an online GP-LVM.")
    parser.add_argument("--version", action="version", version=f"edgetrace {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                parser_class=OneLineParser)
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
