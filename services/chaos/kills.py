"""kill -9 of each service of a live stack mid-work, with the launcher's supervisor restarting it.

``model during add_line``: no acknowledged write may be lost (the restarted server holds at least every
revision it acknowledged) and the server must serve again. ``<service> during a run``: a coordinator run
is traced; after its third step the service is killed; the run must end with its record saved (or, when
the coordinator itself dies, its client gets an error at once and the rig's lease is freed), its model must
hold every line the run reports added, and every service must be back.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgetrace.services.chaos.state import Places
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.launcher.stack import LocalStack, Process
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.messages import Array
from edgetrace.shared.model_messages import (
    AddLineRequest,
    LineReply,
    ModelInfo,
    ResetReply,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import Empty, PoseReply

log = logging.getLogger(__name__)
BACK_S = 120.0
RUN_S = 240.0
POSITIONS = np.linspace(-10.0, 10.0, 11)


@dataclass(frozen=True)
class KillResult:
    """One kill: whether everything held, what was lost, and what happened."""

    name: str
    survived: bool
    lost: int
    note: str


def until(check: Callable[[], bool], timeout_s: float, poll_s: float = 0.1) -> bool:
    """Wait until ``check()`` holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(poll_s)
    return check()


def process(stack: LocalStack, name: str) -> Process:
    return next(p for p in stack.processes if p.name == name)


def kill(proc: Process) -> int:
    """SIGKILL the process group of ``proc`` (as the kernel's OOM killer or a power cut would); its pid."""
    pid = proc.pid
    os.killpg(pid, signal.SIGKILL)
    return pid


def back(stack: LocalStack, names: list[str], old_pid: int, victim: str, timeout_s: float = BACK_S) -> bool:
    """Whether ``victim`` runs again under a new pid with its token, and every service of ``names`` has
    its token, within ``timeout_s``."""
    def ready() -> bool:
        statuses = {s.name: s for s in stack.statuses()}
        v = statuses[victim]
        return (v.pid != old_pid and v.running and (v.key or "").endswith(f"-{v.pid}")
                and all(statuses[n].running and statuses[n].key for n in names))
    return until(ready, timeout_s)


def model_during_add_line(stack: LocalStack, bus: Bus, seed: int, lines: int = 16) -> KillResult:
    """Grow a model line by line, kill the model server while one more add_line is in flight (after a
    seeded fraction of the last add_line's round trip: in the decode, the fit or the file write), and check
    that every acknowledged revision, the one in flight included if it was acknowledged, survived."""
    name = f"kill-model-{seed}"
    rng = np.random.default_rng(seed)
    sensor = EdgeSensor(noise_px=1.0, seed=seed)
    bus.request(keys.model(name, "reset"), Empty(), ResetReply, timeout_s=30.0)
    reference = SetReferenceRequest(taxels=Array.of(sensor.tap(0.0)))
    acked = [bus.request(keys.model(name, "set_reference"), reference, ModelInfo, timeout_s=30.0).revision]

    def add(i: int) -> int:
        line = sensor.line(POSITIONS, float(rng.uniform(-4.0, 4.0)), 0.2 * (i % 3 - 1))
        reply = bus.request(keys.model(name, "add_line"), AddLineRequest(
            taxels=Array.of(line), positions_mm=Array.of(POSITIONS)), LineReply, timeout_s=60.0)
        return reply.revision

    took_s = 0.0
    for i in range(lines):
        started = time.monotonic()
        acked.append(add(i))
        took_s = time.monotonic() - started
    in_flight: list[object] = []
    sender = threading.Thread(target=lambda: in_flight.append(_attempt(lambda: add(lines))), daemon=True)
    model = process(stack, "model")
    sender.start()
    delay_s = float(rng.uniform(0.0, 1.0)) * took_s
    time.sleep(delay_s)
    pid = kill(model)
    sender.join(timeout=90.0)
    if not back(stack, ["router"], pid, "model"):
        return KillResult("model during add_line", False, 1, "the model server did not come back")
    info = _retry(lambda: bus.request(keys.model(name, "info"), Empty(), ModelInfo, timeout_s=30.0))
    if info is None:
        return KillResult("model during add_line", False, 1, "the restarted server does not answer info")
    after = _attempt(lambda: add(lines + 1))
    answered = in_flight[0] if in_flight else None
    acked += [answered] if isinstance(answered, int) else []
    lost = int(info.revision < max(acked))
    served = isinstance(after, int)
    flight = _describe(answered if answered is not None else "no answer")
    next_one = "answered" if served else f"failed: {after}"
    note = (f"killed {delay_s * 1000:.0f} ms into an add_line (the last took {took_s * 1000:.0f} ms); "
            f"the write in flight {flight}; {len(acked)} writes acknowledged in all (last revision "
            f"{max(acked)}); after the restart revision {info.revision}, the next add_line {next_one}")
    return KillResult("model during add_line", lost == 0 and served, lost, note)


def _attempt(call: Callable[[], object]) -> object:
    try:
        return call()
    except EdgetraceError as exc:
        return exc


def _retry(call: Callable[[], ModelInfo], tries: int = 20) -> ModelInfo | None:
    for _ in range(tries):
        result = _attempt(call)
        if isinstance(result, ModelInfo):
            return result
        time.sleep(0.5)
    return None


def _describe(outcome: object) -> str:
    if isinstance(outcome, int):
        return f"was acknowledged (revision {outcome})"
    return f"was not acknowledged ({str(outcome)[:120]})"


def during_run(stack: LocalStack, connect: Callable[[], Bus], victim: str, places: Places, seed: int,
               services: list[str]) -> KillResult:
    """Start a coordinator run, kill ``victim`` after the run's third step, and judge how the run ended."""
    label = f"{victim} during a run"
    model = f"kill-{victim}"
    before = set(_records(places.results))
    steps = threading.Event()
    seen: list[RunProgress] = []

    def on_progress(_key: str, p: RunProgress) -> None:
        seen.append(p)
        if p.step >= 3:
            steps.set()

    outcome: list[object] = []

    def run() -> None:
        outcome.append(_attempt(lambda: bus.request(keys.coordinator(stack_rig(), "run"), request, RunReply,
                                                    timeout_s=RUN_S)))
        steps.set()  # a run that ended before its third step wakes the wait below

    with connect() as bus:
        bus.subscribe(keys.coordinator(stack_rig(), "progress"), RunProgress, on_progress)
        request = RunRequest(stimulus="circle", seed=seed, model=model, settings={"step_mm": 4.0})
        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        if not steps.wait(RUN_S) or outcome:
            runner.join(timeout=RUN_S)
            return KillResult(label, False, 1, f"the run ended before step 3, before the kill: {outcome[:1]}")
        pid = kill(process(stack, victim))
        runner.join(timeout=RUN_S)
    if not back(stack, services, pid, victim):
        return KillResult(label, False, 1, f"{victim} or another service did not come back")
    ended = outcome[0] if outcome else "no answer"
    with connect() as bus:
        if isinstance(ended, RunReply):
            return _judge_reply(bus, label, model, ended)
        return _judge_lost_reply(bus, label, places, before, ended, victim)


def stack_rig() -> str:
    return os.environ.get("EDGETRACE_RIG", "sim")


def _records(results: Path) -> list[str]:
    return sorted(str(p.parent) for p in results.rglob("run.json")) if results.exists() else []


def _judge_reply(bus: Bus, label: str, model: str, reply: RunReply) -> KillResult:
    """A run that replied: its record loads and its model holds every line it reports added."""
    try:
        record = RunRecord.load(reply.record_dir)
    except EdgetraceError as exc:
        return KillResult(label, False, 1, f"the run replied but its record is missing: {exc}")
    info = _retry(lambda: bus.request(keys.model(model, "info"), Empty(), ModelInfo, timeout_s=30.0))
    lines = info.n_lines if info is not None else -1
    lost = int(lines < reply.lines_added)
    note = (f"run ended after {reply.steps} steps ({reply.reason[:130]}); record saved with "
            f"{len(record.taps)} taps; model holds {lines} of "
            f"{reply.lines_added} lines added")
    return KillResult(label, lost == 0, lost, note)


def _judge_lost_reply(bus: Bus, label: str, places: Places, before: set[str], ended: object,
                      victim: str) -> KillResult:
    """No run reply (the coordinator or the router died): the client got an error, the lease is free, the
    coordinator idle; with the coordinator alive throughout, a new record must have been saved."""
    free = until(lambda: _holder(bus) == "", 30.0, 0.2)
    status = bus.request(keys.coordinator(stack_rig(), "status"), Empty(), RunStatus, timeout_s=30.0)
    new = [r for r in _records(places.results) if r not in before]
    needs_record = victim != "coordinator"
    saved = until(lambda: bool([r for r in _records(places.results) if r not in before]), 60.0) \
        if needs_record else bool(new)
    ok = isinstance(ended, EdgetraceError) and free and not status.running and (saved or not needs_record)
    note = (f"the client got {type(ended).__name__}: {str(ended)[:120]}; lease "
            f"{'freed' if free else 'still held'}; coordinator {'idle' if not status.running else 'running'}"
            f"; {'record saved' if saved else 'no record (its process was killed)'}")
    return KillResult(label, ok, 0 if ok else 1, note)


def _holder(bus: Bus) -> str:
    try:
        return bus.request(keys.arm(stack_rig(), "pose"), Empty(), PoseReply, timeout_s=5.0).holder
    except EdgetraceError:
        return "?"
