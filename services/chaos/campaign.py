"""The chaos campaign on a live stack (``LocalStack``: a real router and every service of the sim profile,
plus the bench echo, as processes, restarted by the launcher's supervisor when they die): fuzz every
queryable, kill -9 each service mid-work, and run the corrupted-model-file kinds."""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgetrace.services.chaos import fuzz, kills
from edgetrace.services.chaos.mutate import Mutator
from edgetrace.services.chaos.report import Row
from edgetrace.services.chaos.state import Places, snapshot
from edgetrace.services.chaos.targets import READ_MODEL, Context, Target, sensor_data, targets
from edgetrace.services.launcher.restart import RestartPolicy
from edgetrace.services.launcher.stack import LocalStack, Process
from edgetrace.services.model import faults
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.messages import Array, encode
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ExportReply,
    LineReply,
    ModelInfo,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import (
    ClearRequest,
    Empty,
    LeaseReply,
    LeaseRequest,
    Pose,
    PoseReply,
    ReleaseRequest,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    Truth,
)
from edgetrace.shared.sim_messages import SetStimulus

log = logging.getLogger(__name__)
RIG = "sim"
SERVICES = ["router", "model", "pins", "sim", "coordinator"]
RUN_VICTIMS = ("pins", "sim", "coordinator", "router")
BAD_NAMES = ["x" * 65, "a b", "-1", ".hidden", "名前", "+7"]
"""Key segments no model or tap can have (a side-effecting queryable must refuse them, not create them)."""
UNKNOWN = ["no-such-model", "01", "9" * 30]
"""Segments naming nothing served: a read-only queryable answers not_found, invalid_name, or (a tap id
never seen) timeout after the request's wait."""


@dataclass(frozen=True)
class Plan:
    """How much to do: mutants per fuzz target, the kills, the file kinds (with random bit flips)."""

    per_target: int = 500
    seed: int = 1
    run_kills: tuple[str, ...] = RUN_VICTIMS
    model_kills: int = 3
    flips: int = 0
    files_in_process: bool = True


@contextmanager
def live_stack(workdir: Path) -> Iterator[LocalStack]:
    """The sim profile's stack plus the bench echo, supervised (restarted when a process dies)."""
    stack = LocalStack("sim", log_dir=workdir / "logs", data_dir=workdir / "data", timeout_s=180.0,
                       env={"EDGETRACE_LOG_LEVEL": "WARNING"})
    stack.start()
    stop = threading.Event()
    try:
        env = {**os.environ, "EDGETRACE_ZENOH_CONNECT": stack.endpoint, "EDGETRACE_LOG_LEVEL": "WARNING",
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        env.pop("EDGETRACE_ZENOH_CONFIG", None)
        echo = [sys.executable, "-m", "edgetrace.services.bench_bus"]
        stack.processes.append(Process.start("bench-echo", echo, env, stack.cwd,
                                             workdir / "logs" / "bench-echo.log"))
        with Bus(stack.bus_config) as bus:
            bus.wait_alive(["bench-echo"], timeout_s=120.0)
        supervisor = threading.Thread(target=stack.supervise, daemon=True, args=(
            stop, RestartPolicy(max_restarts=10, first_delay_s=0.2), lambda text: log.warning("%s", text)))
        supervisor.start()
        yield stack
    finally:
        stop.set()
        stack.stop()


def places(workdir: Path) -> Places:
    return Places(models=workdir / "data" / "models", results=workdir / "data" / "results")


class Harness:
    """The campaign's client: holds the rig lease during the fuzz, knows the context of the samples."""

    def __init__(self, stack: LocalStack, bus: Bus, where: Places) -> None:
        self.stack, self.bus, self.places = stack, bus, where
        self.alive_key = bus.announce("chaos")
        self.lease_id = ""

    def prepare(self) -> Context:
        """A stimulus, the lease, a kept tap, the trained read-only model and the models the writes use."""
        b = self.bus
        b.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="circle", seed=2), Truth, timeout_s=60.0)
        self.lease()
        first = TapRequest(pose=Pose(x_mm=-3.0, y_mm=0.0), lease_id=self.lease_id)
        tap = b.request(keys.arm(RIG, "tap"), first, TapReply, timeout_s=60.0)
        b.request(keys.tap_taxels(RIG, tap.tap_id), TaxelsRequest(timeout_s=30.0), TapTaxels, timeout_s=40.0)
        reference, line = sensor_data()
        for name in (READ_MODEL, "chaos-line"):
            b.request(keys.model(name, "set_reference"), SetReferenceRequest(taxels=Array.of(reference)),
                      ModelInfo, timeout_s=60.0)
        other = EdgeSensor(noise_px=1.0, seed=6).line(np.linspace(-10.0, 10.0, 11), -2.0, 0.3)
        for taps in (line, other):
            b.request(keys.model(READ_MODEL, "add_line"), AddLineRequest(
                taxels=Array.of(taps), positions_mm=Array.of(np.linspace(-10.0, 10.0, 11))), LineReply,
                timeout_s=60.0)
        document = b.request(keys.model(READ_MODEL, "export"), Empty(), ExportReply, timeout_s=60.0).document
        return Context(RIG, self.lease_id, self.alive_key, tap.tap_id, document)

    def lease(self) -> None:
        self.lease_id = self.bus.request(keys.arm(RIG, "lease"), LeaseRequest(
            holder="chaos harness", alive_key=self.alive_key), LeaseReply, timeout_s=30.0).lease_id

    def release(self) -> None:
        self.bus.request(keys.arm(RIG, "release"), ReleaseRequest(lease_id=self.lease_id), LeaseReply,
                         timeout_s=30.0)

    def snapshot(self) -> dict[str, object]:
        return snapshot(self.bus, RIG, self.places, timeout_s=30.0)

    def restore(self) -> None:
        """Put right what a valid side-effecting mutant did that would block the next ones: a stop latch."""
        pose = self.bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply, timeout_s=30.0)
        if pose.stopped or pose.fault:
            self.bus.request(keys.arm(RIG, "clear"), ClearRequest(lease_id=self.lease_id), PoseReply,
                             timeout_s=30.0)

    def restarts(self) -> int:
        return sum(len(p.restarts) for p in self.stack.processes) + len(self.stack.dead())


def fuzz_rows(harness: Harness, ctx: Context, plan: Plan) -> list[Row]:
    """Every target fuzzed in turn, then stray wildcard queries; a service that died makes the row lost."""
    rows = []
    for i, target in enumerate(targets(ctx)):
        rows.append(_fuzz_one(harness, target, plan.per_target, plan.seed * 1000 + i))
    for target in targets(ctx):
        if target.endpoint.keyed:
            names = BAD_NAMES + (["1e3", "07"] if target.endpoint.keyed == "tap" else [])
            names += [] if target.side_effect else UNKNOWN
            rows.append(_row(fuzz.bad_keys(harness.bus, target, names, harness.snapshot), harness, 0))
    side_effect_keys = {t.key for t in targets(ctx) if t.side_effect}
    empties = Mutator(encode(Empty()), plan.seed)
    payloads: list[bytes | None] = [None, encode(Empty()), b"\x80"]
    payloads += [empties.draw().payload for _ in range(max(plan.per_target // 20, 5))]
    result = fuzz.wildcard(harness.bus, f"{keys.PREFIX}/**", payloads, side_effect_keys, harness.snapshot)
    rows.append(_row(result, harness, 0))
    return rows


def _fuzz_one(harness: Harness, target: Target, count: int, seed: int) -> Row:
    restarts = harness.restarts()
    result = fuzz.fuzz(harness.bus, target, count, seed, harness.snapshot, harness.restore)
    return _row(result, harness, restarts)


def _row(result: fuzz.FuzzResult, harness: Harness, restarts_before: int) -> Row:
    died = harness.restarts() - restarts_before
    lost = result.lost + died
    note = f"{result.valid} valid" if result.valid else "valid requests to keys that name nothing"
    if result.refusals:
        note = (f"each query refused by {min(result.refusals)}-{max(result.refusals)} side-effecting "
                "queryables (as stray), answered by the read-only ones")
    if result.side_effects or result.not_sent:
        note += f", {result.side_effects} acted"
        note += f" (on {', '.join(sorted(result.changed))})" if result.changed else ""
        note += f", {result.not_sent} valid side-effecting not sent"
    if result.slowest_s:
        note += f"; slowest reply {result.slowest_s:.2f} s"
    if died:
        note += f"; {died} service deaths"
    if result.failures:
        note += "; " + " / ".join(result.failures[:2])
    return Row("fuzz", result.target, result.tried, result.tried - lost if lost <= result.tried else 0,
               lost, note)


def kill_rows(stack: LocalStack, harness: Harness, plan: Plan) -> list[Row]:
    """The kills, one by one, each waited out until every service is back."""
    rows = []
    for i in range(plan.model_kills):
        rows.append(_kill_row(kills.model_during_add_line(stack, harness.bus, plan.seed * 100 + i)))
    for i, victim in enumerate(plan.run_kills):
        connect = lambda: Bus(stack.bus_config)  # noqa: E731 - a fresh session each time: the router may die
        rows.append(_kill_row(kills.during_run(stack, connect, victim, harness.places, plan.seed + i,
                                               SERVICES)))
    return rows


def _kill_row(result: kills.KillResult) -> Row:
    return Row("kill -9", result.name, 1, int(result.survived), result.lost, result.note)


def file_rows(plan: Plan) -> list[Row]:
    """edgetrace.services.model.faults: every corrupted-file kind (and random bit flips), in process and
    served."""
    rows = faults.run(flips=plan.flips, seed=plan.seed)
    if plan.files_in_process:
        rows.append(faults.served_at_once())
    return [Row("corrupted file", r.kind, 1, int(r.survived), r.lost, r.reason) for r in rows]


def run(plan: Plan, workdir: Path | None = None) -> list[Row]:
    """The whole campaign; returns its rows."""
    with tempfile.TemporaryDirectory(prefix="edgetrace-chaos-") as tmp:
        work = workdir or Path(tmp)
        where = places(work)
        with live_stack(work) as stack, Bus(stack.bus_config) as bus:
            harness = Harness(stack, bus, where)
            ctx = harness.prepare()
            rows = fuzz_rows(harness, ctx, plan)
            rows.append(_alive_row(stack))
            harness.release()
            rows += kill_rows(stack, harness, plan)
        rows += file_rows(plan)
    return rows


def _alive_row(stack: LocalStack) -> Row:
    """No service of the stack died during the fuzz."""
    restarts = sum(len(p.restarts) for p in stack.processes)
    dead = [p.name for p in stack.dead()]
    ok = restarts == 0 and not dead
    note = "every process kept its pid" if ok else f"{restarts} restarts, dead: {dead}"
    return Row("fuzz", "services alive (same pids)", len(stack.processes), len(stack.processes) if ok else 0,
               0 if ok else max(restarts, len(dead)), note)


