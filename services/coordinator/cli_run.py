"""``edgetrace run``: one way to start a run, everywhere. The command asks the coordinator service of a
stack to run (``coordinator/run``), shows its ``coordinator/progress`` in a progress bar, and writes the
record the reply carries into ``--out``.

Which stack: ``--connect ENDPOINT`` or EDGETRACE_ZENOH_CONNECT / EDGETRACE_ZENOH_CONFIG if given (a router
that does not answer is an error within seconds); else the stack on this machine's default port
(``make up``, compose) if one answers; else, for the sim, a local stack started for this run and stopped
after (``--local`` or ``--data DIR`` forces that). Every flag and the output folder are checked before
the stack is even reached, and the service checks the rest (the model, its output folder, the rig lease)
before the first tap.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from edgetrace.services.coordinator.checks import policy_env, prepare_out_dir
from edgetrace.services.coordinator.presets import DEFAULT_PRESET, PresetName, preset
from edgetrace.services.coordinator.scoring import Metrics, format_table
from edgetrace.services.coordinator.settings import ENV_PREFIX, PolicySettings
from edgetrace.services.observe import cli as observe_cli
from edgetrace.shared import connect, keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.config import rig_name
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import BusError, ConfigError, EdgetraceError, NoResponder, RemoteError
from edgetrace.shared.rig_messages import Empty

STIMULI = ("circle", "flower", "brick", "banana")
RUNS_DIR = Path("results/runs")
RUN_TIMEOUT_S = 6 * 3600.0
"""How long to wait for a run's reply (a real rig's 300 steps take well under an hour)."""
LOCAL_RIG = "sim"

FLAGS = {"step_mm": "--step", "taps_per_line": "--taps-per-line", "max_steps": "--max-steps",
         "seed": "--seed", "model": "--model", "out_dir": "--out", "stimulus_json": "--stimulus-file",
         "stimulus": "--stimulus", "preset": "--preset", "fresh": "--fresh"}
"""Request fields and the flags that set them: errors name the flag."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags, in groups other commands' options can join (``--view`` / ``--record`` next to output)."""
    _what_arguments(p)
    _policy_arguments(p)
    _stack_arguments(p)
    _output_arguments(p)


def _what_arguments(p: argparse.ArgumentParser) -> None:
    what = p.add_mutually_exclusive_group()
    what.add_argument("--stimulus", choices=STIMULI, help="a built-in stimulus of the simulator")
    what.add_argument("--stimulus-file", type=Path, metavar="PATH", help="a stimulus outline in JSON")
    p.add_argument("--rig", default=None, metavar="NAME",
                   help="the rig to run on (default EDGETRACE_RIG, else sim); a real rig names no stimulus "
                        "and is scored without a truth")
    p.add_argument("--model", default=None, metavar="NAME",
                   help="the model to train (default RIG-STIMULUS, e.g. sim-circle; RIG-run without a "
                        "stimulus)")
    p.add_argument("--fresh", action="store_true",
                   help="reset the model first if it exists (without it, an existing model is refused)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the simulated noise (>= 0)")


def _policy_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--step", type=float, default=None, metavar="MM", help="exploration step (default 5 mm)")
    p.add_argument("--taps-per-line", type=int, default=None, metavar="N", help="taps per line (default 21)")
    p.add_argument("--preset", choices=[str(p) for p in PresetName], default=str(DEFAULT_PRESET),
                   help="'paper' = the policy as published; 'improved' (default) = with the named rules "
                        "of services/coordinator/rules.py")
    p.add_argument("--max-steps", type=int, default=None, metavar="N", help="step limit (default 300)")


def _stack_arguments(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    connect.add_connect_to(where)
    where.add_argument("--local", action="store_true",
                       help="start a local sim stack for this run even if a stack answers")
    p.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help="a local stack's volumes (models, results; default .edgetrace/volumes/); "
                        "implies --local")


def _output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help=f"output folder (default {RUNS_DIR}/RUN_ID)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    observe_cli.add_run_arguments(p)  # --view [PORT], --record PATH, --no-record, --frames-every, --jpeg


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=os.environ.get("EDGETRACE_LOG_LEVEL", "WARNING").upper())
    try:
        rig = keys.check_name(args.rig or rig_name(), "--rig")
        request = request_from_args(args)
        prepare_out_dir(args.out or RUNS_DIR)
        with tempfile.TemporaryDirectory(prefix="edgetrace-recording-") as staging:
            with _stack(args, rig) as bus, observe_cli.observing(bus, args, Path(staging), rig):
                reply = run_remote(bus, rig, request, args.no_progress)
            out = save_record(reply, args.out or RUNS_DIR / reply.run_id)
            _move_recording(Path(staging), out)
    except EdgetraceError as exc:
        print(f"edgetrace run: {in_cli_words(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("edgetrace run: interrupted; a run already started goes on in the coordinator service "
              "(its record goes to the service's results folder)", file=sys.stderr)
        return 130
    print_outcome(reply, out)
    return 0 if reply.completed else 1


def request_from_args(args: argparse.Namespace) -> RunRequest:
    """The run request the flags (over EDGETRACE_POLICY_*) ask for, checked here as the service would."""
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0; got {args.seed} instead")
    if args.model is not None:
        keys.check_name(args.model, "--model")
    flags = {k: v for k, v in (("step_mm", args.step), ("taps_per_line", args.taps_per_line),
                               ("max_steps", args.max_steps)) if v is not None}
    settings = {**policy_env(), **flags}
    preset(args.preset).replace(**settings)  # every setting checked now, not after the stack started
    stimulus_json = None
    if args.stimulus_file is not None:
        try:
            stimulus_json = args.stimulus_file.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"cannot read {args.stimulus_file}: {exc}", field="stimulus_json") from exc
    try:
        return RunRequest(stimulus=args.stimulus, stimulus_json=stimulus_json, seed=args.seed,
                          preset=args.preset, settings=settings, model=args.model, fresh=args.fresh,
                          return_files=True)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def run_remote(bus: Bus, rig: str, request: RunRequest, quiet: bool) -> RunReply:
    """Ask the rig's coordinator service to run ``request``, showing its progress until the reply."""
    try:
        status = bus.request(keys.coordinator(rig, "status"), Empty(), RunStatus, timeout_s=5.0)
    except NoResponder:
        raise ConfigError(f"no coordinator service serves rig {rig!r} on this stack: is "
                          "'python -m edgetrace.services.coordinator' running there with "
                          f"EDGETRACE_RIG={rig}? "
                          "(or pass the stack's rig with --rig)") from None
    if status.running:
        raise RemoteError("conflict", f"a run is already going on rig {rig} ({status.run_id}); wait for it "
                          "to end")
    with _progress_bar(quiet) as show:
        bus.subscribe(keys.coordinator(rig, "progress"), RunProgress, lambda _key, msg: show(msg))
        try:
            return bus.request(keys.coordinator(rig, "run"), request, RunReply, timeout_s=RUN_TIMEOUT_S)
        except NoResponder:
            raise BusError(f"the coordinator service of rig {rig!r} went away during the run (it died or "
                           "was stopped); a run it started keeps its record under its results root") from None


def save_record(reply: RunReply, out: Path) -> Path:
    """Write the record's files the reply carries into ``out``."""
    if not reply.files:
        raise BusError(f"the coordinator returned no record files; the record is at {reply.record_dir} "
                       "on the service's host")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, data in reply.files.items():
            (out / name).write_bytes(data)
    except OSError as exc:
        raise ConfigError(f"cannot write the record into {out}: {exc}; the service kept it at "
                          f"{reply.record_dir}", field="out_dir") from exc
    return out


def print_outcome(reply: RunReply, out: Path) -> None:
    metrics = json.loads(reply.files["metrics.json"]) if "metrics.json" in reply.files else None
    if metrics is not None:
        print(format_table(Metrics(**metrics)))
    print(f"model:  {reply.model} (edgetrace model info {reply.model})")
    if "run.png" in reply.files:
        print(f"plot:   {out / 'run.png'}")
    print(f"record: {out / 'run.json'} (+ taps.npz, metrics.json; run {reply.run_id}, also kept by the "
          f"service at {reply.record_dir})")
    if (out / observe_cli.RECORDING).exists():
        print(f"recording: {out / observe_cli.RECORDING} (MCAP: open it in Foxglove)")


def _move_recording(staging: Path, out: Path) -> None:
    """The recording, made aside until the run's record arrived (a refused run leaves no folder), moved
    into the run's folder."""
    made = staging / observe_cli.RECORDING
    if made.exists():
        shutil.move(made, out / observe_cli.RECORDING)


def in_cli_words(exc: EdgetraceError) -> str:
    """The error in the command's words: flags (``--step``) and variables, not request field names."""
    message = exc.message
    if exc.field == "model" and exc.code == "conflict":
        return re.sub(r"; start it afresh.*$", "; pass --fresh to start it afresh, or --model NAME to train "
                      "another", message)
    text = _flags(message)
    field = FLAGS.get(exc.field or "", exc.field)
    return f"{field}: {text}" if field else text


def _flags(text: str) -> str:
    names = {**{n: f"{ENV_PREFIX}{n.upper()}" for n in PolicySettings.__dataclass_fields__},
             **{n: flag for n, flag in FLAGS.items() if "_" in n}}  # plain words ("model") stay words
    return re.sub(r"(?<![\w-])(" + "|".join(sorted(names, key=len, reverse=True)) + r")(?![\w-])",
                  lambda m: names[m.group(1)], text)


@contextlib.contextmanager
def _stack(args: argparse.Namespace, rig: str) -> Iterator[Bus]:
    """A session on the stack the run goes to (see the module's docstring)."""
    if connect.configured(args):
        if args.data is not None:
            raise ConfigError("--data is for a local stack; the stack named by --connect or "
                              "EDGETRACE_ZENOH_* keeps its own volumes")
        with connect.open_bus(connect.bus_config(args), connect.source(args)) as bus:
            yield bus
        return
    if not (args.local or args.data is not None):
        probe = connect.bus_config(argparse.Namespace(connect=connect.DEFAULT_ENDPOINT), timeout_s=1.0)
        try:
            bus = Bus(probe)
        except BusError:
            pass
        else:
            print(f"using the stack at {connect.DEFAULT_ENDPOINT}", file=sys.stderr)
            with bus:
                yield bus
            return
    if rig != LOCAL_RIG:
        raise ConfigError(f"no stack answers for rig {rig!r} and a local stack is a simulator ('sim'): "
                          "pass the rig's stack with --connect ENDPOINT (or EDGETRACE_ZENOH_CONNECT)")
    from edgetrace.services.launcher.stack import LocalStack

    print("starting a local sim stack for this run…", file=sys.stderr)
    with LocalStack(profile="sim", data_dir=args.data) as stack, connect.open_bus(stack.bus_config) as bus:
        yield bus


@contextlib.contextmanager
def _progress_bar(disabled: bool) -> Iterator[Callable[[RunProgress], None]]:
    from tqdm import tqdm

    bar = tqdm(desc="tracing", unit="step", disable=disabled, file=sys.stderr, dynamic_ncols=True)

    def show(p: RunProgress) -> None:
        bar.n = p.step
        bar.set_postfix(taps=p.taps, lines=p.lines_added, phase=p.phase, refresh=False)
        bar.refresh()

    try:
        yield show
    finally:
        bar.close()
