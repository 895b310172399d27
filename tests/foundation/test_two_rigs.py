"""Two simulated rigs on one bus: two sims, two pins services and two coordinator services (rigs a and b)
trace the circle at the same time through one router and one model server, each into its own model, and
nothing of one rig reaches the other: its tap events, frames, taxels, progress and records stay its own;
``edgetrace status`` lists both rigs and the compose healthcheck tells them apart.

Each rig's sim renders a different number of frames per tap (a: 5, b: 7), so every frame, every tap event
and every taxels answer says which rig's camera it came from: a pins service that saw the other rig's
frames would answer with the wrong ``frames_used`` (or no answer at all)."""

from __future__ import annotations

import subprocess
import sys
import threading
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.model.client import ModelClient
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.rig_messages import Frame, TapEvent, TapTaxels, TaxelsRequest

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]
ROOT = Path(__file__).resolve().parents[2]
RIG_SERVICES = ["sim", "pins", "coordinator"]


@dataclass(frozen=True)
class Rig:
    name: str
    frames_per_tap: int
    seed: int
    model: str
    step_mm: float


# Short runs (6 taps per line, large steps); b's smaller step takes more taps: tap ids a never uses.
RIGS = (Rig("a", 5, 1, "a-circle", 20.0), Rig("b", 7, 2, "b-circle", 15.0))


class Heard:
    """What the test's session hears on every rig's keys, grouped by the rig its key names."""

    def __init__(self, bus: Bus) -> None:
        self.events: dict[str, list[TapEvent]] = defaultdict(list)
        self.frames: dict[str, list[tuple[int, int]]] = defaultdict(list)
        self.progress: dict[str, list[RunProgress]] = defaultdict(list)
        self._lock = threading.Lock()
        every_rig = f"{keys.PREFIX}/rig/*"
        bus.subscribe(f"{every_rig}/arm/tap_event", TapEvent, self._keep(self.events))
        bus.subscribe(f"{every_rig}/camera/frames", Frame, self._on_frame)
        bus.subscribe(f"{every_rig}/coordinator/progress", RunProgress, self._keep(self.progress))

    def _keep(self, into: dict[str, list[Any]]) -> Callable[[str, Any], None]:
        def on_sample(key: str, msg: Any) -> None:
            with self._lock:
                into[_rig_of(key)].append(msg)

        return on_sample

    def _on_frame(self, key: str, frame: Frame) -> None:
        with self._lock:
            self.frames[_rig_of(key)].append((frame.tap_id, frame.index))


def _rig_of(key: str) -> str:
    return key.split("/")[3]  # edgetrace/@v1/rig/{rig}/...


def _start_rigs(router: Any, tmp_path: Path) -> None:
    """One model server; per rig a sim, a pins service and a coordinator, started together."""
    router.spawn("edgetrace.services.model", EDGETRACE_MODEL_STORE_DIR=str(tmp_path / "models"))
    for rig in RIGS:
        env = {"EDGETRACE_RIG": rig.name}
        router.spawn("edgetrace.sim", EDGETRACE_SIM_FRAMES_PER_TAP=str(rig.frames_per_tap), **env)
        router.spawn("edgetrace.services.pins", EDGETRACE_PINS_KEEP_TAPS="1000", **env)
        router.spawn("edgetrace.services.coordinator",
                     EDGETRACE_COORDINATOR_OUT_ROOT=str(tmp_path / rig.name / "runs"),
                     **env)


def _trace_both(bus: Bus, tmp_path: Path) -> dict[str, RunReply]:
    """Start both runs at once (one thread each) and return their replies by rig."""
    replies: dict[str, RunReply] = {}
    failures: list[BaseException] = []

    def trace(rig: Rig) -> None:
        request = RunRequest(stimulus="circle", seed=rig.seed, model=rig.model,
                             settings={"step_mm": rig.step_mm, "taps_per_line": 6},
                             out_dir="record")  # under the rig's coordinator's results root
        try:
            replies[rig.name] = bus.request(keys.coordinator(rig.name, "run"), request, RunReply,
                                            timeout_s=600.0)
        except BaseException as exc:  # reported by the main thread
            failures.append(exc)

    threads = [threading.Thread(target=trace, args=(rig,)) for rig in RIGS]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not failures, failures
    return replies


def _edgetrace(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_two_rigs_trace_at_once_on_one_bus_without_cross_talk(router: Any, bus: Bus, tmp_path: Path) -> None:
    _start_rigs(router, tmp_path)
    for rig in RIGS:
        assert bus.wait_alive([*RIG_SERVICES, "model"], timeout_s=180.0, rig=rig.name) == {
            *RIG_SERVICES, "model"}
    heard = Heard(bus)
    replies = _trace_both(bus, tmp_path)

    records = {rig.name: RunRecord.load(replies[rig.name].record_dir) for rig in RIGS}
    for rig in RIGS:
        reply, record = replies[rig.name], records[rig.name]
        assert reply.completed, (rig.name, reply.reason)
        assert Path(reply.record_dir) == (tmp_path / rig.name / "runs" / "record").resolve()
        assert record.rig == rig.name and record.model == rig.model
        assert len(record.taps) == reply.taps_total
    a, b = (records[rig.name].taps for rig in RIGS)
    assert max(a[0].started_s, b[0].started_s) < min(a[-1].ended_s, b[-1].ended_s), "the runs overlapped"
    assert {t.tap_id for t in b} - {t.tap_id for t in a}, "b used tap ids that a did not"

    for rig in RIGS:
        _check_events_and_frames(rig, heard, records[rig.name])
        _check_progress(rig, heard, replies[rig.name])
    _check_taxels(bus, records)
    _check_models(bus, replies)
    _check_status(router.endpoint)
    _check_health(router)


def _check_events_and_frames(rig: Rig, heard: Heard, record: RunRecord) -> None:
    """The rig's keys carried its own taps only: every tap of its record, each with its own frame count."""
    tap_ids = {tap.tap_id for tap in record.taps}
    events = heard.events[rig.name]
    assert Counter((e.tap_id, e.phase) for e in events) == Counter(
        {(t, phase): 1 for t in tap_ids for phase in ("start", "end")}), rig.name
    assert {e.frames for e in events if e.phase == "end"} == {rig.frames_per_tap}
    per_tap: dict[int, list[int]] = defaultdict(list)
    for tap_id, index in heard.frames[rig.name]:
        per_tap[tap_id].append(index)
    assert set(per_tap) == tap_ids
    assert all(sorted(indices) == list(range(rig.frames_per_tap)) for indices in per_tap.values()), rig.name


def _check_progress(rig: Rig, heard: Heard, reply: RunReply) -> None:
    progress = heard.progress[rig.name]
    assert progress and {p.run_id for p in progress} == {reply.run_id}
    assert progress[-1].done and progress[-1].taps == reply.taps_total


def _check_taxels(bus: Bus, records: dict[str, RunRecord]) -> None:
    """Each pins service answers a tap id with its own rig's tap (its frame count, the taxels its run
    recorded), also for the ids both rigs used; an id only the other rig used it never saw."""
    wait = TaxelsRequest(timeout_s=1.0)
    for rig in RIGS:
        other = next(r for r in RIGS if r is not rig)
        mine = {tap.tap_id: tap for tap in records[rig.name].taps}
        for tap_id, tap in mine.items():
            got = bus.request(keys.tap_taxels(rig.name, tap_id), TaxelsRequest(), TapTaxels, timeout_s=30.0)
            assert got.tap_id == tap_id and got.frames_used == rig.frames_per_tap
            assert np.array_equal(np.asarray(got.taxels.numpy(), dtype=float), tap.taxels)
        only_other = {tap.tap_id for tap in records[other.name].taps} - set(mine)
        for tap_id in only_other:
            with pytest.raises(RemoteError, match="was never seen"):
                bus.request(keys.tap_taxels(rig.name, tap_id), wait, TapTaxels, timeout_s=30.0)


def _check_models(bus: Bus, replies: dict[str, RunReply]) -> None:
    """One model per rig, named by its RunRequest, each as large as its own run left it."""
    assert sorted(m.name for m in ModelClient.list(bus).models) == sorted(rig.model for rig in RIGS)
    for rig in RIGS:
        assert ModelClient(bus, rig.model).info().n_taps == replies[rig.name].taps_in_model


def _check_status(endpoint: str) -> None:
    """``edgetrace status`` lists each rig's services under that rig, and the model server rig-less."""
    done = _edgetrace("edgetrace.services.cli", "status", "--connect", endpoint)
    assert done.returncode == 0, done.stderr
    rows = {tuple(line.split()[:2]) for line in done.stdout.splitlines()[1:-1]}
    expected = {("-", "model"), ("-", "router")} | {(rig.name, s) for rig in RIGS for s in RIG_SERVICES}
    assert rows == expected, done.stdout
    assert done.stdout.splitlines()[-1].startswith("2 rigs: a, b"), done.stdout


def _check_health(router: Any) -> None:
    """The compose healthcheck finds a rig's service on that rig only; the rig-less model on any rig."""
    for args, healthy in ((["pins", "--rig", "a"], True), (["coordinator", "--rig", "b"], True),
                          (["pins", "--rig", "c"], False), (["model", "--rig", "c"], True)):
        done = subprocess.run([sys.executable, "-m", "edgetrace.services.launcher.health", *args], cwd=ROOT,
                              env=router.env(), capture_output=True, text=True, timeout=120)
        assert (done.returncode == 0) == healthy, (args, done.stderr)
        if not healthy:
            assert "on rig 'c'" in done.stderr
