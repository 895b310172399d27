"""``edgetrace run``: trace one stimulus end to end and write the metrics, the plot and the run record.

With no router configured (neither EDGETRACE_ZENOH_CONNECT nor EDGETRACE_ZENOH_CONFIG) the local sim
stack is started for the run and stopped after; otherwise the running stack is used.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from services.coordinator.driver import Progress
from services.coordinator.presets import DEFAULT_PRESET, PresetName, preset
from services.coordinator.runner import Holder, RunOutcome, RunSpec, execute
from services.coordinator.scoring import format_table
from services.observe import cli as observe_cli
from shared.bus import Bus, BusConfig
from shared.config import rig_name
from shared.errors import EdgetraceError
from shared.lease import holder_name

STIMULI = ("circle", "flower", "brick", "banana")
NEEDED = ("model", "pins")


def add_arguments(p: argparse.ArgumentParser) -> None:
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--stimulus", choices=STIMULI, help="a built-in stimulus of the simulator")
    what.add_argument("--stimulus-file", type=Path, metavar="PATH", help="a stimulus outline in JSON")
    p.add_argument("--step", type=float, default=None, metavar="MM", help="exploration step (default 5 mm)")
    p.add_argument("--taps-per-line", type=int, default=None, metavar="N", help="taps per line (default 21)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the simulated noise")
    p.add_argument("--preset", choices=[str(p) for p in PresetName], default=str(DEFAULT_PRESET),
                   help="'paper' = the policy as published; 'improved' (default) = with the named rules "
                        "of services/coordinator/rules.py")
    p.add_argument("--max-steps", type=int, default=None, metavar="N", help="step limit (default 300)")
    p.add_argument("--out", type=Path, default=Path("results/run"), metavar="DIR", help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    observe_cli.add_run_arguments(p)  # --view [PORT], --record PATH, --no-record, --frames-every, --jpeg


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=os.environ.get("EDGETRACE_LOG_LEVEL", "WARNING").upper())
    try:
        spec = spec_from_args(args)
        with _stack() as config, Bus(config) as bus:
            bus.wait_alive(NEEDED, timeout_s=60.0)
            holder = Holder(holder_name("edgetrace run"), bus.announce("run"))
            with observe_cli.observing(bus, args, args.out), _progress_bar(args.no_progress) as show:
                outcome = execute(bus, spec, args.out, holder, on_progress=show)
    except EdgetraceError as exc:
        print(f"edgetrace run: {exc}", file=sys.stderr)
        return 2
    print_outcome(outcome)
    return 0 if outcome.record.completed else 1


def spec_from_args(args: argparse.Namespace) -> RunSpec:
    changes = {k: v for k, v in (("step_mm", args.step), ("taps_per_line", args.taps_per_line),
                                 ("max_steps", args.max_steps)) if v is not None}
    policy = preset(args.preset, **changes)
    stimulus_json = None
    if args.stimulus_file is not None:
        try:
            stimulus_json = args.stimulus_file.read_text()
        except OSError as exc:
            raise EdgetraceError(f"cannot read --stimulus-file {args.stimulus_file}: {exc}") from exc
    return RunSpec(policy=policy, stimulus=args.stimulus, stimulus_json=stimulus_json, seed=args.seed,
                   rig=rig_name())


def print_outcome(outcome: RunOutcome) -> None:
    print(format_table(outcome.metrics))
    print(f"plot:   {outcome.plot}")
    print(f"record: {outcome.out_dir / 'run.json'} (+ taps.npz, metrics.json)")
    if (outcome.out_dir / observe_cli.RECORDING).exists():
        print(f"recording: {outcome.out_dir / observe_cli.RECORDING} (MCAP: open it in Foxglove)")


@contextlib.contextmanager
def _stack() -> Iterator[BusConfig]:
    """The running stack if a router is configured, else a local sim stack for this run only."""
    if os.environ.get("EDGETRACE_ZENOH_CONNECT") or os.environ.get("EDGETRACE_ZENOH_CONFIG"):
        yield BusConfig.from_env()
        return
    from services.launcher.stack import LocalStack

    print("starting the local sim stack (no EDGETRACE_ZENOH_CONNECT set)…", file=sys.stderr)
    with LocalStack(profile="sim") as stack:
        yield stack.bus_config


@contextlib.contextmanager
def _progress_bar(disabled: bool) -> Iterator[Callable[[Progress], None]]:
    from tqdm import tqdm

    bar = tqdm(desc="tracing", unit="step", disable=disabled, file=sys.stderr, dynamic_ncols=True)

    def show(p: Progress) -> None:
        bar.n = p.step
        bar.set_postfix(taps=p.taps, lines=p.lines_added, phase=p.phase, refresh=False)
        bar.refresh()

    try:
        yield show
    finally:
        bar.close()
