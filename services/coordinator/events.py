"""The run's event stream: turns the run record's entries (the Recorder's listeners) and the run's start
and end into RunEvents (shared/run_events.py) and publishes them on ``coordinator/events``."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from edgetrace.services.coordinator.record import CollectedLine, EdgeRecord, RunRecord, TapRecord
from edgetrace.services.coordinator.scoring import Metrics
from edgetrace.shared.messages import Array
from edgetrace.shared.rig_messages import Pose
from edgetrace.shared.run_events import (
    EdgeDone,
    LineDone,
    PhaseDone,
    PredictionDone,
    RunEnd,
    RunEvent,
    RunStart,
    TapDone,
)

Publish = Callable[[RunEvent], None]


def _pose(p: tuple[float, float, float]) -> Pose:
    return Pose(x_mm=float(p[0]), y_mm=float(p[1]), theta_rad=float(p[2]))


def tap_done(t: TapRecord) -> TapDone:
    return TapDone(index=t.index, tap_id=t.tap_id, phase=t.phase, step=t.step, commanded=_pose(t.commanded),
                   reached=_pose(t.reached), taxels=Array.of(np.asarray(t.taxels, dtype=float)),
                   pins_found=t.pins_found, started_s=t.started_s, ended_s=t.ended_s)


def line_done(ln: CollectedLine) -> LineDone:
    return LineDone(step=ln.step, phase=ln.phase, taps=list(ln.taps), centre_mm=list(ln.centre),
                    direction=list(ln.direction), positions_mm=list(ln.positions_mm), edge_mm=ln.edge_mm,
                    phi=ln.phi, bracketed=ln.bracketed, added=ln.added, revision=ln.revision,
                    contact=ln.contact, labels=ln.labels)


class RunEvents:
    """Numbers and publishes one run's events; ``on_entry`` is a Recorder listener. A phase event goes
    out before the first tap of each new phase."""

    def __init__(self, publish: Publish, run_id: str) -> None:
        self.publish, self.run_id = publish, run_id
        self._seq = 0
        self._phase = ""
        self._lock = threading.Lock()

    def _send(self, **part: object) -> None:
        with self._lock:
            event = RunEvent(run_id=self.run_id, seq=self._seq, stamp_s=time.time(), **part)  # type: ignore[arg-type]
            self._seq += 1
            self.publish(event)

    def start(self, record: RunRecord, outline_mm: np.ndarray | None) -> None:
        outline = Array.of(np.asarray(outline_mm, dtype=float)) if outline_mm is not None else None
        self._send(start=RunStart(settings=dict(record.settings), stimulus=record.stimulus, seed=record.seed,
                                  rig=record.rig, model=record.model, start=_pose(record.start),
                                  outline_mm=outline))

    def on_entry(self, kind: str, entry: TapRecord | CollectedLine | EdgeRecord) -> None:
        if kind == "tap" and isinstance(entry, TapRecord):
            if entry.phase != self._phase:
                self._phase = entry.phase
                self._send(phase=PhaseDone(phase=entry.phase, step=entry.step))
            self._send(tap=tap_done(entry))
        elif kind == "prediction" and isinstance(entry, TapRecord):
            self._send(prediction=PredictionDone(index=entry.index, r_mm=entry.r_mm, phi=entry.phi,
                                                 r_sd_mm=entry.r_sd_mm, revision=entry.revision or 0))
        elif kind == "line" and isinstance(entry, CollectedLine):
            self._send(line=line_done(entry))
        elif kind == "edge" and isinstance(entry, EdgeRecord):
            self._send(edge=EdgeDone(step=entry.step, x_mm=entry.x_mm, y_mm=entry.y_mm, source=entry.source))

    def end(self, m: Metrics) -> None:
        self._send(end=RunEnd(completed=m.completed, reason=m.reason, steps=m.steps, taps_total=m.taps_total,
                              taps_in_model=m.taps_in_model, lines_added=m.lines_added, wall_s=m.wall_s,
                              mean_error_mm=m.mean_error_mm, sd_error_mm=m.sd_error_mm))
