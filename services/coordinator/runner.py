"""One run over the bus, as the CLI and the coordinator service both do it: load the stimulus (sim),
reset the model, trace, score against the truth, and write the record, the metrics and the plot; every
entry of the record is published on ``coordinator/events`` as it is made (services/coordinator/events.py)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.coordinator.driver import ContourFollower, Progress
from services.coordinator.events import RunEvents
from services.coordinator.plot import plot_run
from services.coordinator.presets import Policy
from services.coordinator.record import RunRecord
from services.coordinator.rig import ZenohRig
from services.coordinator.scoring import Metrics, score
from services.model.client import ModelClient
from shared import keys
from shared.bus import Bus
from shared.errors import ConfigError, NoResponder, NotFound, RemoteError, RequestTimeout
from shared.lease import rig_lease
from shared.rig_messages import Empty, NeutralReply, Truth

log = logging.getLogger(__name__)

METRICS_JSON = "metrics.json"
PLOT_PNG = "run.png"


@dataclass(frozen=True)
class RunSpec:
    """What to run: the stimulus to load in the simulator (none on a real rig), seed, settings, names."""

    policy: Policy
    stimulus: str | None = None
    stimulus_json: str | None = None
    seed: int = 0
    rig: str = "sim"
    model: str = "contour"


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


def execute(bus: Bus, spec: RunSpec, out_dir: str | Path, holder: Holder,
            on_progress: Callable[[Progress], None] | None = None, *,
            run_id: str | None = None) -> RunOutcome:
    """Run ``spec`` on the stack ``bus`` reaches, holding the rig's lease (a second run on the rig is
    refused at once, naming the holder); the record is saved whatever the run's end. Its events go out
    as run ``run_id`` (default: the output folder's name)."""
    events = RunEvents(bus.publisher(keys.coordinator(spec.rig, keys.CoordinatorOp.EVENTS)),
                       run_id or Path(out_dir).resolve().name)
    with rig_lease(bus, spec.rig, holder.name, holder.alive_key) as lease_id:
        truth = prepare_rig(bus, spec)
        model = ModelClient(bus, spec.model)
        model.reset()
        record = RunRecord(settings=spec.policy.as_dict(), seed=spec.seed, rig=spec.rig, model=spec.model,
                           stimulus=truth.name if truth is not None else spec.stimulus)
        follower = ContourFollower(ZenohRig(bus, spec.rig, lease_id=lease_id), model, spec.policy,
                                   record=record, on_progress=on_progress)
        outline = truth.outline_mm.numpy().astype(float) if truth is not None else None
        events.start(follower.record, outline)
        follower.rec.listeners.append(events.on_entry)
        follower.run()
    outcome = write_outputs(record, outline, out_dir)
    events.end(outcome.metrics)
    return outcome


def write_outputs(record: RunRecord, outline: np.ndarray | None, out_dir: str | Path) -> RunOutcome:
    """Score ``record`` and write run.json, taps.npz, metrics.json and run.png into ``out_dir``."""
    out = Path(out_dir)
    record.save(out)
    metrics = score(record, outline)
    (out / METRICS_JSON).write_text(json.dumps(metrics.as_dict(), indent=1) + "\n")
    plot = plot_run(record, out / PLOT_PNG, outline_mm=outline)
    return RunOutcome(record, metrics, out, plot, outline)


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
    from shared.sim_messages import SetStimulus

    request = SetStimulus(stimulus=spec.stimulus_json or spec.stimulus or "", seed=spec.seed)
    try:
        return bus.request(keys.sim_stimulus(spec.rig), request, Truth, timeout_s=30.0)
    except NoResponder as exc:
        raise ConfigError(f"rig {spec.rig!r} has no simulator to load a stimulus into "
                          "(is 'python -m sim' running? on a real rig, name no stimulus)") from exc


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


def run_id() -> str:
    return time.strftime("run-%Y%m%d-%H%M%S")
