"""``edgetrace model list|info|predict|export|import|reset``: query a model server from the shell.

The router is ``--connect``, else EDGETRACE_ZENOH_CONNECT (or EDGETRACE_ZENOH_CONFIG), else this
machine's default port (tcp/127.0.0.1:7447, where ``make up`` and compose put it); a router that does not
answer is reported within ``--timeout`` seconds (default 1.5). ``predict`` reads taxels from a .npy or
.json file (one tap of 2 × pins values — 254 for the 127-pin TacTip — or k of them for a batch) and
prints one JSON line per tap.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import msgspec
import numpy as np

from edgetrace.services.model.client import ModelClient
from edgetrace.shared import connect
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import EdgetraceError, MessageError

ACTIONS = ("list", "info", "predict", "export", "import", "reset")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=ACTIONS, help="what to do")
    p.add_argument("name", nargs="?", help="model name (every action but list)")
    p.add_argument("file", nargs="?", type=Path,
                   help="predict: taxels (.npy/.json); export: output file; import: document file")
    p.add_argument("--replace", action="store_true", help="import: overwrite an existing model")
    connect.add_connect_to(p)
    p.add_argument("--timeout", type=float, default=connect.CONNECT_TIMEOUT_S, metavar="S",
                   help="how long to wait for the router (default %(default)s s)")


def run(args: argparse.Namespace) -> int:
    try:
        _check(args)
        args.taxels = read_taxels(args.file) if args.action == "predict" else None  # before connecting
        with connect.open_bus(connect.bus_config(args, args.timeout), connect.source(args)) as bus:
            print(_do(bus, args))
    except (EdgetraceError, OSError) as exc:
        print(f"edgetrace model {args.action}: {exc}", file=sys.stderr)
        return 2
    return 0


def _check(args: argparse.Namespace) -> None:
    if args.action != "list" and not args.name:
        raise MessageError(f"'{args.action}' needs a model name")
    if args.action in ("predict", "export", "import") and args.file is None:
        raise MessageError(f"'{args.action}' needs a file")


def _do(bus: Bus, args: argparse.Namespace) -> str:
    if args.action == "list":
        return _json(ModelClient.list(bus))
    client = ModelClient(bus, args.name)
    if args.action == "info":
        return _json(client.info())
    if args.action == "predict":
        taxels = args.taxels
        preds = client.predict_batch(taxels) if taxels.ndim == 2 else [client.predict(taxels)]
        return "\n".join(json.dumps(p.__dict__) for p in preds)
    if args.action == "export":
        document = client.export()
        args.file.write_bytes(document)
        return f"wrote {args.file} ({len(document)} bytes)"
    if args.action == "import":
        return _json(client.import_(args.file.read_bytes(), replace=args.replace))
    return _json(client.reset())


def read_taxels(path: Path) -> np.ndarray:
    """Taxels from a .npy file or a JSON array (D, or k×D; D = 2 × pins, the model's reference tap's)."""
    if path.suffix not in (".npy", ".json"):
        raise MessageError(f"taxels file must be .npy or .json; got {path.name!r} instead")
    try:
        raw = np.load(path, allow_pickle=False) if path.suffix == ".npy" else json.loads(path.read_text())
        values = np.asarray(raw, dtype=np.float64)
    except (ValueError, TypeError) as exc:
        what = "a .npy array" if path.suffix == ".npy" else "a JSON array of numbers"
        raise MessageError(f"{path} must hold {what} (one tap of 2 x pins values, or k of them); "
                           f"{_short(exc)}") from None
    if values.ndim not in (1, 2) or values.size == 0:
        raise MessageError(f"{path} must hold one tap (D values) or k taps (k x D); got shape "
                           f"{values.shape} instead")
    return values


def _short(exc: Exception) -> str:
    """The first line of a parser's error."""
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _json(msg: object) -> str:
    return msgspec.json.encode(msg).decode()
