"""One run over the bus, as the coordinator service does it (``edgetrace run`` asks the service): check
the output folder and the model, take the rig's lease, load the stimulus (sim), trace, score against the
truth when there is one, and write the record, the metrics and the plot; every entry of the record is
published on ``coordinator/events`` as it is made (services/coordinator/events.py).

Everything that can be refused is refused before the first tap: an output folder that cannot be written,
a model that exists when the run was not told to start it afresh, a rig another run holds.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgetrace.services.coordinator.checks import prepare_out_dir
from edgetrace.services.coordinator.driver import ContourFollower, Progress
from edgetrace.services.coordinator.events import RunEvents
from edgetrace.services.coordinator.plot import plot_run
from edgetrace.services.coordinator.presets import Policy
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.coordinator.rig import ZenohRig
from edgetrace.services.coordinator.scoring import Metrics, score
from edgetrace.services.model.client import ModelClient
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.coordinator_messages import RECORD_FILES
from edgetrace.shared.errors import ConfigError, Conflict, NoResponder, NotFound, RemoteError, RequestTimeout
from edgetrace.shared.lease import rig_lease
from edgetrace.shared.rig_messages import Empty, NeutralReply, Truth

log = logging.getLogger(__name__)

METRICS_JSON = "metrics.json"
PLOT_PNG = "run.png"
NO_STIMULUS = "run"
"""The stimulus part of the default model name when the run names no stimulus (a real rig)."""


@dataclass(frozen=True)
class RunSpec:
    """What to run: the stimulus to load in the simulator (none on a real rig), seed, settings, the model
    to train (``fresh``: reset it first if it exists; otherwise an existing model is refused)."""

    policy: Policy
    stimulus: str | None = None
    stimulus_json: str | None = None
    seed: int = 0
    rig: str = "sim"
    model: str = ""
    fresh: bool = False

    def model_name(self) -> str:
        return self.model or default_model_name(self.rig, self.stimulus, self.stimulus_json)


@dataclass(frozen=True)
class RunOutcome:
    record: RunRecord
    metrics: Metrics
    out_dir: Path
    plot: Path
    outline_mm: np.ndarray | None


@dataclass(frozen=True)
class Holder:
    """Who runs: a name for people and the liveliness token that frees the rig lease when it goes."""

    name: str
    alive_key: str


def default_model_name(rig: str, stimulus: str | None, stimulus_json: str | None) -> str:
    """One model per rig and stimulus: ``sim-circle``, ``sim-peanut`` (a stimulus file's name),
    ``irb120-run`` (no stimulus named: a real rig's object)."""
    what = stimulus or NO_STIMULUS
    if stimulus_json is not None:
        try:
            doc = json.loads(stimulus_json)
        except ValueError:
            doc = None
        name = doc.get("name") if isinstance(doc, dict) else None
        what = name if isinstance(name, str) and name else "custom"
    return keys.check_name(f"{rig}-{what}", "model name")


def execute(bus: Bus, spec: RunSpec, out_dir: str | Path, holder: Holder,
            on_progress: Callable[[Progress], None] | None = None, *,
            run_id: str | None = None) -> RunOutcome:
    """Run ``spec`` on the stack ``bus`` reaches, holding the rig's lease (a second run on the rig is
    refused at once, naming the holder); the record is saved whatever the run's end. Its events go out
    as run ``run_id`` (default: the output folder's name)."""
    out = prepare_out_dir(out_dir)
    name = spec.model_name()
    events = RunEvents(bus.publisher(keys.coordinator(spec.rig, keys.CoordinatorOp.EVENTS)),
                       run_id or out.resolve().name)
    with rig_lease(bus, spec.rig, holder.name, holder.alive_key) as lease_id:
        model = ModelClient(bus, name)
        exists = check_model(model, fresh=spec.fresh)
        truth = prepare_rig(bus, spec)
        if exists:
            model.reset()
            log.info("model %s reset for a fresh run", name)
        record = RunRecord(settings=spec.policy.as_dict(), seed=spec.seed, rig=spec.rig, model=name,
                           stimulus=truth.name if truth is not None else spec.stimulus)
        follower = ContourFollower(ZenohRig(bus, spec.rig, lease_id=lease_id), model, spec.policy,
                                   record=record, on_progress=on_progress)
        outline = truth.outline_mm.numpy().astype(float) if truth is not None else None
        events.start(follower.record, outline)
        follower.rec.listeners.append(events.on_entry)
        follower.run()
    outcome = write_outputs(record, outline, out)
    events.end(outcome.metrics)
    return outcome


def check_model(model: ModelClient, *, fresh: bool) -> bool:
    """Whether ``model`` exists; an existing model without ``fresh`` is refused (Conflict, field
    ``model``): its reference tap fixes r = 0 and cannot be taken again, so a second run cannot continue
    it, and starting it afresh (a reset) must be asked for."""
    try:
        info = model.info()
    except RemoteError as exc:
        if exc.code != NotFound.code:
            raise
        return False
    if not fresh:
        raise Conflict(f"model {model.name!r} already exists (revision {info.revision}, {info.n_taps} taps, "
                       f"{info.n_lines} lines); start it afresh (fresh) or name another model", field="model")
    return True


def write_outputs(record: RunRecord, outline: np.ndarray | None, out_dir: str | Path) -> RunOutcome:
    """Score ``record`` and write run.json, taps.npz, metrics.json and run.png into ``out_dir``."""
    out = Path(out_dir)
    record.save(out)
    metrics = score(record, outline)
    (out / METRICS_JSON).write_text(json.dumps(metrics.as_dict(), indent=1) + "\n")
    plot = plot_run(record, out / PLOT_PNG, outline_mm=outline, metrics=metrics)
    return RunOutcome(record, metrics, out, plot, outline)


def record_files(out_dir: Path) -> dict[str, bytes]:
    """The record's files by name (those of RECORD_FILES that exist)."""
    return {name: (out_dir / name).read_bytes() for name in RECORD_FILES if (out_dir / name).is_file()}


def prepare_rig(bus: Bus, spec: RunSpec) -> Truth | None:
    """Load the stimulus into the simulator if one is named, recapture the neutral frame, and return the
    ground truth (None on a rig that has none, the real one)."""
    truth: Truth | None
    if spec.stimulus is not None or spec.stimulus_json is not None:
        truth = _set_stimulus(bus, spec)
    else:
        try:
            truth = bus.request(keys.sim_truth(spec.rig), Empty(), Truth, timeout_s=5.0)
        except (NoResponder, RequestTimeout):
            log.info("rig %s has no ground truth (a real rig): the run is not scored", spec.rig)
            truth = None
    _recapture_neutral(bus, spec.rig)
    return truth


def _set_stimulus(bus: Bus, spec: RunSpec) -> Truth:
    from edgetrace.shared.sim_messages import SetStimulus

    request = SetStimulus(stimulus=spec.stimulus_json or spec.stimulus or "", seed=spec.seed)
    try:
        return bus.request(keys.sim_stimulus(spec.rig), request, Truth, timeout_s=30.0)
    except NoResponder as exc:
        raise ConfigError(f"rig {spec.rig!r} has no simulator to load a stimulus into "
                          "(is 'python -m edgetrace.sim' running? on a real rig, name no stimulus)") from exc


def _recapture_neutral(bus: Bus, rig: str) -> None:
    """Ask the pins service to take a fresh no-contact frame; with no camera frame yet (the sim publishes
    frames only during taps) it takes the next tap's first frame, which is out of contact, instead."""
    try:
        bus.request(keys.neutral(rig), Empty(), NeutralReply, timeout_s=30.0)
    except NoResponder:
        log.warning("no pins service answers %s; taps will fail", keys.neutral(rig))
    except RemoteError as exc:
        if exc.code != NotFound.code:
            raise
        log.info("pins: %s", exc.message)


_counter = itertools.count()
_counter_lock = threading.Lock()


def run_id() -> str:
    """A run id unique on this host: the time to the microsecond, the process and a counter
    (``run-20261215-160405-123456-4711-0``); sorted by time as text."""
    with _counter_lock:
        n = next(_counter)
    stamp = time.time()
    micro = int(stamp * 1_000_000) % 1_000_000
    return f"run-{time.strftime('%Y%m%d-%H%M%S', time.localtime(stamp))}-{micro:06d}-{os.getpid()}-{n}"
