"""The corrupted-model-file suite: every kind of damage a store file can take, tried on a store of models.

A kind survives when the server starts, reports the damaged entry (``models/list`` problems, with a reason),
refuses every request on its name, leaves the folder exactly as it was (bytes, file types, link targets),
and every other model answers exactly (to the bit) as before. ``lost`` counts the models that did not
(a good model missing or answering differently, or the damaged one loading with changed predictions).

    python -m edgetrace.services.model.faults [--flips N] [--seed S] [--process]   # the full campaign (chaos)

``run()`` is the fast suite (every kind, in process; tests/model/test_store_faults.py runs it);
``run(flips=N)`` adds N random single-bit flips anywhere in a file, and ``served_at_once()`` puts every
kind in one store behind a real router and model-server process.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import os
import shutil
import socket
import stat
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from edgetrace.services.model.server import ModelServer
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.state import ModelState
from edgetrace.services.model.store import MAX_FILE_BYTES, SUFFIX, wrap
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared.errors import Conflict, EdgetraceError
from edgetrace.shared.messages import Array, encode
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ImportRequest,
    PredictBatchRequest,
    SetReferenceRequest,
)
from edgetrace.shared.process import stop_all
from edgetrace.shared.rig_messages import Empty
from edgetrace.shared.service import one_blas_thread

GOOD = ("good-a", "good-b")
VICTIM = "victim"
POSITIONS = np.linspace(-10.0, 10.0, 21)
AT_ONCE = "every kind at once, real process"
NUMERIC_FIELDS = ("taxels", "r_mm", "line", "lines.phi", "lines.edge_mm", "lines.added_s", "sigma_n",
                  "log_sigma_f", "log_l_r", "log_l_phi", "created_s", "updated_s")


@dataclass(frozen=True)
class FaultRow:
    """One kind of damage: whether everything held, how many models were lost or changed, and why."""

    kind: str
    survived: bool
    lost: int
    reason: str


@dataclass(frozen=True)
class Sample:
    """A good model to damage: its ModelDocument, its store file, and another model's store file."""

    document: bytes
    file: bytes
    other_file: bytes


Corrupt = Callable[[Path, str, Sample], str]   # damage the folder's entry for a name; return the entry's name


def build_store(folder: Path) -> None:
    """The good models (two trained, one with σn 1.5) and the victim, grown line by line as online."""
    server = ModelServer(ModelSettings(store_dir=str(folder)))
    for i, name in enumerate((*GOOD, VICTIM)):
        s = EdgeSensor(noise_px=1.0, seed=7 + i)
        server.set_reference(name, SetReferenceRequest(taxels=Array.of(s.tap(0.0)), sigma_n=1.0 + 0.5 * i))
        for edge, angle in ((1.3, 0.0), (-2.1, 0.35 * (i - 1)))[: 2 - i % 2]:
            line = s.line(POSITIONS, edge, angle)
            server.add_line(name, AddLineRequest(taxels=Array.of(line), positions_mm=Array.of(POSITIONS)))


def answers(server: ModelServer, name: str) -> bytes:
    """Everything a client sees of a model, as bytes: its info and a batch of predictions."""
    s = EdgeSensor(noise_px=1.0, seed=99)
    taxels = np.array([s.tap(float(r)) for r in np.linspace(-7.0, 7.0, 6)])
    reply = server.predict_batch(name, PredictBatchRequest(taxels=Array.of(taxels)))
    return encode(server.info(name, Empty())) + encode(reply)


def sample(folder: Path, name: str) -> Sample:
    """The victim's model renamed ``name`` (so it is a good file of that name until damaged)."""
    victim = _document_of((folder / f"{VICTIM}{SUFFIX}").read_bytes())
    document = ModelState.from_document(victim, name).to_document()
    return Sample(document, wrap(document), (folder / f"{GOOD[0]}{SUFFIX}").read_bytes())


def _document_of(file: bytes) -> bytes:
    """The ModelDocument inside a store file."""
    return bytes(msgspec.msgpack.decode(file)["document"])


# --- the kinds of damage ----------------------------------------------------------------------------

def _bytes(make: Callable[[Sample], bytes]) -> Corrupt:
    def corrupt(folder: Path, name: str, s: Sample) -> str:
        (folder / f"{name}{SUFFIX}").write_bytes(make(s))
        return name
    return corrupt


def _flipped(offset: int, bit: int) -> Callable[[Sample], bytes]:
    return lambda s: _flip(s.file, offset, bit)


def _flip(data: bytes, offset: int, bit: int = 0) -> bytes:
    out = bytearray(data)
    out[offset] ^= 1 << bit
    return bytes(out)


def _at(needle: Callable[[Sample], bytes], shift: int = 0) -> Callable[[Sample], bytes]:
    """A bit flip inside the first occurrence of ``needle`` in the file."""
    def make(s: Sample) -> bytes:
        part = needle(s)
        where = s.file.find(part)
        if not part or where < 0 or s.file.find(part, where + 1) >= 0:
            raise ValueError(f"the suite's needle {part!r} is not in the file exactly once")
        return _flip(s.file, where + shift)
    return make


def _in_array(field: str) -> Callable[[Sample], bytes]:
    """A flip of the lowest bit of the middle element of an array (little-endian: its first byte)."""
    def make(s: Sample) -> bytes:
        data = bytes(msgspec.msgpack.decode(s.document)[field]["data"])
        item = np.dtype(msgspec.msgpack.decode(s.document)[field]["dtype"]).itemsize
        return _at(lambda _: data, (len(data) // 2) // item * item)(s)
    return make


def _edited(change: Callable[[dict[str, Any]], None]) -> Corrupt:
    """A file with a recomputed, valid checksum around a changed document (crafted, or written by a bug)."""
    def make(s: Sample) -> bytes:
        doc = msgspec.msgpack.decode(s.document)
        change(doc)
        return wrap(msgspec.msgpack.encode(doc))
    return _bytes(make)


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(doc: dict[str, Any]) -> None:
        if path.startswith("lines."):
            doc["lines"][-1][path[6:]] = value
        elif isinstance(doc.get(path), dict):
            arr = np.frombuffer(doc[path]["data"], np.dtype(doc[path]["dtype"]).newbyteorder("<"))
            values = arr.astype("<f8").reshape(doc[path]["shape"])
            values.flat[-1] = value
            doc[path] = {"dtype": "float64", "shape": list(values.shape), "data": values.tobytes()}
        else:
            doc[path] = value
    return change


def _array(path: str, **fields: Any) -> Callable[[dict[str, Any]], None]:
    return lambda doc: doc[path].update(fields)


def _entry(make: Callable[[Path, Sample], None]) -> Corrupt:
    def corrupt(folder: Path, name: str, s: Sample) -> str:
        path = folder / f"{name}{SUFFIX}"
        path.unlink(missing_ok=True)
        make(path, s)
        return name
    return corrupt


def _symlink_to_copy(path: Path, s: Sample) -> None:
    """A symlink to a good copy outside the store folder, beside it (so it goes with the trial's folder)."""
    outside = path.parent.parent / f"{path.parent.name}-outside" / path.name
    outside.parent.mkdir(exist_ok=True)
    outside.write_bytes(s.file)
    path.symlink_to(outside)


def _sparse(path: Path, _s: Sample) -> None:
    with open(path, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)


def _socket(path: Path, _s: Sample) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.bind(str(path))


def _bad_name(folder: Path, name: str, s: Sample) -> str:
    bad = f"{name} not a name!"
    (folder / f"{bad}{SUFFIX}").write_bytes(s.file)
    return bad


def kinds() -> dict[str, Corrupt]:
    """Every kind of damage, by name."""
    found: dict[str, Corrupt] = {
        "empty file": _bytes(lambda s: b""),
        "truncated to half": _bytes(lambda s: s.file[: len(s.file) // 2]),
        "truncated by one byte": _bytes(lambda s: s.file[:-1]),
        "truncated to 8 bytes": _bytes(lambda s: s.file[:8]),
        "random bytes": _bytes(lambda s: np.random.default_rng(5).bytes(len(s.file))),
        "zeroed 4 KiB block": _bytes(lambda s: s.file[:4096] + bytes(4096) + s.file[8192:]),
        "one extra byte": _bytes(lambda s: s.file + b"\x00"),
        "bit flip in the file header": _bytes(lambda s: _flip(s.file, 3)),
        "bit flip in the checksum": _bytes(_at(lambda s: msgspec.msgpack.decode(s.file)["sha256"], 17)),
        "bit flip in the document header": _bytes(_at(lambda s: s.document[:24], 5)),
        "bit flip in the taxels": _bytes(_in_array("taxels")),
        "bit flip in r_mm": _bytes(_in_array("r_mm")),
        "bit flip in the line ids": _bytes(_in_array("line")),
        "bit flip in a line angle": _bytes(_at(lambda s: msgspec.msgpack.encode(
            msgspec.msgpack.decode(s.document)["lines"][-1]["phi"]), 8)),
        "length header past the end": _bytes(lambda s: s.file.replace(
            b"\xc6" + len(s.document).to_bytes(4, "big"), b"\xc6\x7f\xff\xff\xff", 1)),
        "huge array shape": _edited(_array("taxels", shape=[2**40, 254])),
        "taxels of the wrong width": _edited(lambda d: d["taxels"].update(
            shape=[d["taxels"]["shape"][0] * 2, 127])),
        "r_mm of the wrong length": _edited(lambda d: d["r_mm"].update(shape=[1], data=bytes(8))),
        "complex taxels": _edited(_array("taxels", dtype="complex64")),
        "negative sigma_n": _edited(_set("sigma_n", -1.03)),
        "zero sigma_n": _edited(_set("sigma_n", 0.0)),
        "absurd sigma_n": _edited(_set("sigma_n", 1e300)),
        "absurd sigma_f": _edited(_set("log_sigma_f", 45.0)),
        "absurd length scale": _edited(_set("log_l_r", -40.0)),
        "absurd line angle": _edited(_set("lines.phi", 1e6)),
        "line of no taps": _edited(_set("lines.taps", 0)),
        "line id out of range": _edited(_set("line", 99.0)),
        "fractional line id": _edited(_set("line", 0.5)),
        "reference moved off r = 0": _edited(lambda d: d["r_mm"].update(
            dtype="float64", data=np.full(d["r_mm"]["shape"], 0.25).astype("<f8").tobytes())),
        "revision 0": _edited(_set("revision", 0)),
        "sigma_n as text": _edited(_set("sigma_n", "1.03")),
        "lines as a number": _edited(_set("lines", 3)),
        "missing field": _edited(lambda d: d.pop("sigma_n")),
        "wrong schema version": _edited(_set("v", 2)),
        "wrong document version": _edited(_set("doc_version", 2)),
        "wrong document format": _edited(_set("format", "other-gplvm")),
        "wrong store file version": _bytes(lambda s: msgspec.msgpack.encode(
            {**msgspec.msgpack.decode(s.file), "version": 2})),
        "another model's file renamed": _bytes(lambda s: s.other_file),
        "another model's bare document renamed": _bytes(lambda s: _document_of(s.other_file)),
        "FIFO": _entry(lambda path, s: os.mkfifo(path)),
        "directory": _entry(lambda path, s: path.mkdir()),
        "symlink to a good copy": _entry(_symlink_to_copy),
        "dangling symlink": _entry(lambda path, s: path.symlink_to(path.with_name("nowhere"))),
        "unix socket": _entry(_socket),
        "file over the size limit": _entry(_sparse),
        "not a model name": _bad_name,
    }
    for field in NUMERIC_FIELDS:
        found[f"NaN in {field}"] = _edited(_set(field, math.nan))
        found[f"inf in {field}"] = _edited(_set(field, -math.inf if field == "line" else math.inf))
    return found


# --- trying them ------------------------------------------------------------------------------------

def snapshot(folder: Path) -> dict[str, tuple[str, str]]:
    """Every entry of the folder: its type and content (SHA-256 of a file's bytes, a link's target)."""
    out: dict[str, tuple[str, str]] = {}
    with os.scandir(folder) as scan:
        for entry in scan:
            mode = entry.stat(follow_symlinks=False).st_mode
            if stat.S_ISLNK(mode):
                out[entry.name] = ("link", os.readlink(entry.path))
            elif stat.S_ISREG(mode):
                out[entry.name] = ("file", hashlib.sha256(Path(entry.path).read_bytes()).hexdigest())
            else:
                out[entry.name] = (f"mode {stat.S_IFMT(mode):o}", "")
    return out


def _changed(server: ModelServer, name: str, expected: bytes) -> bool:
    try:
        return answers(server, name) != expected
    except EdgetraceError:
        return True


def _refuses(server: ModelServer, name: str, document: bytes) -> bool:
    """Whether every request on the damaged name is refused (reading and writing alike)."""
    requests: list[tuple[Callable[..., Any], Any]] = [
        (server.info, Empty()), (server.export, Empty()), (server.reset, Empty()),
        (server.set_reference, SetReferenceRequest(taxels=Array.of(np.zeros(254)))),
        (server.import_, ImportRequest(document=document, replace=True))]
    for op, req in requests:
        try:
            op(name, req)
        except Conflict:
            continue
        return False
    return True


def verdict(kind: str, folder: Path, entry: str, baseline: dict[str, bytes], document: bytes) -> FaultRow:
    """Start a server on the damaged folder and check everything the suite promises."""
    before = snapshot(folder)
    try:
        server = ModelServer(ModelSettings(store_dir=str(folder)))
    except Exception as exc:  # the campaign reports any failure to start as a row, never raises
        return FaultRow(kind, False, len(GOOD), f"the server did not start: {exc!r}")
    listing = server.list(Empty())
    problems = {Path(p.file).name[: -len(SUFFIX)]: p.error for p in listing.problems}
    loaded = entry in {m.name for m in listing.models}
    lost = sum(_changed(server, name, baseline[name]) for name in GOOD)
    lost += int(loaded and _changed(server, entry, baseline[VICTIM]))
    refused = not loaded and _refuses(server, entry, document)
    unchanged = snapshot(folder) == before
    survived = bool(problems.get(entry)) and refused and unchanged and lost == 0
    reason = problems.get(entry) or ("loaded as a model" if loaded else "not reported")
    if not refused:
        reason += "; a request on it was not refused"
    if not unchanged:
        reason += "; the folder changed"
    return FaultRow(kind, survived, lost, reason)


def trial(kind: str, corrupt: Corrupt, base: Path, baseline: dict[str, bytes]) -> FaultRow:
    """One kind of damage on a fresh copy of the good store."""
    with tempfile.TemporaryDirectory(prefix="edgetrace-faults-") as tmp:
        folder = Path(tmp) / "models"
        shutil.copytree(base, folder, symlinks=True)
        s = sample(base, VICTIM)
        entry = corrupt(folder, VICTIM, s)
        return verdict(kind, folder, entry, baseline, s.other_file)


@contextmanager
def good_store() -> Iterator[tuple[Path, dict[str, bytes]]]:
    """A folder of good models and what each answers."""
    with tempfile.TemporaryDirectory(prefix="edgetrace-faults-base-") as tmp:
        base = Path(tmp)
        build_store(base)
        server = ModelServer(ModelSettings(store_dir=str(base)))
        yield base, {name: answers(server, name) for name in (*GOOD, VICTIM)}


def run(flips: int = 0, seed: int = 12, only: Iterable[str] | None = None) -> list[FaultRow]:
    """One row per kind (or only those named), plus one for ``flips`` random single-bit flips."""
    chosen = kinds()
    if only is not None:
        chosen = {kind: chosen[kind] for kind in only}
    with good_store() as (base, baseline):
        rows = [trial(kind, corrupt, base, baseline) for kind, corrupt in chosen.items()]
        if flips:
            rows.append(_random_flips(base, baseline, flips, seed))
    return rows


def _random_flips(base: Path, baseline: dict[str, bytes], flips: int, seed: int) -> FaultRow:
    rng = np.random.default_rng(seed)
    size = len(sample(base, VICTIM).file)
    spots = [(int(rng.integers(size)), int(rng.integers(8))) for _ in range(flips)]
    rows = [trial(f"bit {bit} of byte {at}", _bytes(_flipped(at, bit)), base, baseline) for at, bit in spots]
    failed = [r for r in rows if not r.survived]
    reason = f"{flips - len(failed)} of {flips} reported" + (f"; first failure: {failed[0].kind}: "
                                                              f"{failed[0].reason}" if failed else "")
    return FaultRow(f"random bit flips (seed {seed})", not failed, sum(r.lost for r in rows), reason)


def served_at_once(timeout_s: float = 60.0) -> FaultRow:
    """Every kind in one store, each under its own name, served by a real model-server process behind a
    real router: it must come up, list each damaged entry, and answer the good models as in process."""
    from edgetrace.services.model.client import ModelClient
    from edgetrace.shared.bus import Bus, BusConfig

    with good_store() as (base, baseline), tempfile.TemporaryDirectory(prefix="edgetrace-faults-") as tmp:
        folder = Path(tmp) / "models"
        shutil.copytree(base, folder, symlinks=True)
        (folder / f"{VICTIM}{SUFFIX}").unlink()
        damaged = {corrupt(folder, f"k{i:02d}", sample(base, f"k{i:02d}"))
                   for i, corrupt in enumerate(kinds().values())}
        before = snapshot(folder)
        with _served(folder) as endpoint, Bus(BusConfig(connect=(endpoint,), connect_timeout_s=10.0)) as bus:
            try:
                bus.wait_alive(["model"], timeout_s=timeout_s)
            except EdgetraceError as exc:
                return FaultRow(AT_ONCE, False, len(GOOD), f"no model server: {exc}")
            listing = ModelClient.list(bus)
            lost = sum(_served_answers(bus, name) != baseline[name] for name in GOOD)
        unchanged = snapshot(folder) == before
    reported = {Path(p.file).name[: -len(SUFFIX)] for p in listing.problems if p.error}
    loaded = damaged & {m.name for m in listing.models}
    survived = damaged <= reported and not loaded and lost == 0 and unchanged
    reason = (f"{len(reported & damaged)} of {len(damaged)} damaged entries reported, "
              f"{len(GOOD) - lost} of {len(GOOD)} good models answering identically")
    reason += "" if unchanged else "; the folder changed"
    return FaultRow(AT_ONCE, survived, lost + len(loaded), reason)


def _served_answers(bus: Any, name: str) -> bytes:
    from edgetrace.shared import keys
    from edgetrace.shared.keys import ModelOp
    from edgetrace.shared.model_messages import ModelInfo, PredictionBatchReply

    s = EdgeSensor(noise_px=1.0, seed=99)
    taxels = np.array([s.tap(float(r)) for r in np.linspace(-7.0, 7.0, 6)])
    info = bus.request(keys.model(name, ModelOp.INFO), Empty(), ModelInfo, timeout_s=10.0)
    batch = bus.request(keys.model(name, ModelOp.PREDICT_BATCH), PredictBatchRequest(taxels=Array.of(taxels)),
                        PredictionBatchReply, timeout_s=30.0)
    return encode(info) + encode(batch)


@contextmanager
def _served(folder: Path) -> Iterator[str]:
    """A router and a model server (child processes, one BLAS thread) on a free loopback port."""
    from edgetrace.shared.router import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "EDGETRACE_ZENOH_CONNECT": endpoint, "EDGETRACE_MODEL_STORE_DIR": str(folder),
           "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "EDGETRACE_LOG_LEVEL": "WARNING"}
    router = [sys.executable, "-m", "edgetrace.shared.router", "--listen", endpoint]
    procs = [subprocess.Popen(router, env=env)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "edgetrace.services.model"], env=env,
                                      stderr=subprocess.DEVNULL))
        yield endpoint
    finally:
        stop_all(reversed(procs), timeout_s=10.0)


def table(rows: list[FaultRow]) -> str:
    """The rows as a Markdown table, with a total: kinds tried / survived / models lost."""
    lines = ["| kind | survived | lost | reported as |", "|---|---|---|---|"]
    lines += [f"| {r.kind} | {'yes' if r.survived else 'NO'} | {r.lost} | {r.reason[:100]} |" for r in rows]
    survived = sum(r.survived for r in rows)
    lines.append(f"| **{len(rows)} tried** | **{survived}** | **{sum(r.lost for r in rows)}** | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the table of the full campaign; exit 1 if any kind did not survive or any model was lost."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flips", type=int, default=500, help="random single-bit flips to try (0: none)")
    parser.add_argument("--seed", type=int, default=12, help="seed of the random flips")
    parser.add_argument("--process", action="store_true",
                        help="also serve every kind at once from a real model-server process")
    args = parser.parse_args(argv)
    one_blas_thread()
    logging.basicConfig(level=logging.CRITICAL)
    rows = run(flips=args.flips, seed=args.seed)
    if args.process:
        rows.append(served_at_once())
    print(table(rows))
    return 0 if all(r.survived and r.lost == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
