"""Fills a RunRecord as the driver goes: one place that turns taps, predictions, lines and edge estimates
into the record's entries, and adds up where the time went. Listeners are told of every entry as it is
made (the run's event stream, services/coordinator/events.py, is one)."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from typing import Literal

import numpy as np

from edgetrace.services.coordinator.record import (
    CollectedLine,
    EdgeRecord,
    RunRecord,
    TapRecord,
    finite_or_none,
)
from edgetrace.services.coordinator.rig import TapSample
from edgetrace.services.coordinator.trace import Contact, Frame, Phase
from edgetrace.shared.rig_messages import Pose

log = logging.getLogger(__name__)

Entry = Literal["tap", "prediction", "line", "edge"]
Listener = Callable[[Entry, TapRecord | CollectedLine | EdgeRecord], None]
"""Called with the kind of entry and the entry itself (for "prediction", the tap it was made of)."""


class Recorder:
    """Appends to ``record``; tap indices are positions in ``record.taps``."""

    def __init__(self, record: RunRecord) -> None:
        self.record = record
        self.listeners: list[Listener] = []

    def _notify(self, kind: Entry, entry: TapRecord | CollectedLine | EdgeRecord) -> None:
        """Tell every listener; a failing listener is logged and never stops the run."""
        for listener in self.listeners:
            try:
                listener(kind, entry)
            except Exception:
                log.exception("a run record listener failed on a %s entry", kind)

    def tap(self, sample: TapSample, commanded: Pose, phase: Phase, step: int) -> TapRecord:
        entry = TapRecord(
            index=len(self.record.taps), tap_id=sample.tap_id, phase=str(phase), step=step,
            commanded=(commanded.x_mm, commanded.y_mm, commanded.theta_rad),
            reached=(sample.reached.x_mm, sample.reached.y_mm, sample.reached.theta_rad),
            taxels=sample.taxels, pins_found=sample.pins_found, started_s=sample.started_s,
            ended_s=sample.ended_s)
        self.record.taps.append(entry)
        self._notify("tap", entry)
        return entry

    def prediction(self, r_mm: float, phi: float, r_sd_mm: float, revision: int) -> None:
        """What the model said of the last tap."""
        tap = self.record.taps[-1]
        tap.r_mm, tap.phi = finite_or_none(r_mm), finite_or_none(phi)
        tap.r_sd_mm, tap.revision = finite_or_none(r_sd_mm), int(revision)
        self._notify("prediction", tap)

    def line(self, step: int, phase: Phase, taps: Sequence[TapRecord], frame: Frame, positions: np.ndarray,
             edge_mm: float, *, contact: Contact, bracketed: bool = False, added: bool = False,
             revision: int = -1, phi: float = 0.0, labels: str = "") -> CollectedLine:
        """A line of taps: given to the model (``revision`` ≥ 0) or kept in the record only (−1)."""
        line = CollectedLine(step=step, phase=str(phase), taps=[t.index for t in taps],
                             centre=(float(frame.point[0]), float(frame.point[1])),
                             direction=(float(frame.normal[0]), float(frame.normal[1])),
                             positions_mm=positions.tolist(), edge_mm=float(edge_mm),
                             phi=finite_or_none(phi) or 0.0, bracketed=bracketed, added=added,
                             revision=revision, contact=str(contact), labels=labels)
        self.record.lines.append(line)
        self._notify("line", line)
        return line

    def restart(self, step: int, reason: str, start: Pose, first_read: Pose | None = None) -> None:
        """The trace starts again from ``start``: its lines, edges and calibration so far are kept apart in
        ``restarts`` (the taps stay: they were taken), so what is scored is the new trace. ``first_read``:
        where the new start was first put, before it was read again (rules.CornerStart)."""
        rec = self.record
        entry = {"step": step, "reason": reason, "start": rec.start,
                 "new_start": (start.x_mm, start.y_mm, start.theta_rad),
                 "calibration": rec.calibration, "lines": [asdict(ln) for ln in rec.lines],
                 "edges": [asdict(e) for e in rec.edges]}
        if first_read is not None:
            entry["first_read"] = (first_read.x_mm, first_read.y_mm, first_read.theta_rad)
        rec.restarts.append(entry)
        rec.start = (start.x_mm, start.y_mm, start.theta_rad)
        rec.lines, rec.edges, rec.calibration = [], [], {}

    def edge(self, point: np.ndarray, step: int, source: str) -> None:
        entry = EdgeRecord(step=step, x_mm=float(point[0]), y_mm=float(point[1]), source=str(source))
        self.record.edges.append(entry)
        self._notify("edge", entry)

    @contextlib.contextmanager
    def timed(self, what: str) -> Iterator[None]:
        """Add the time spent in the block to the record's ``timings_s[what]``."""
        started = time.perf_counter()
        try:
            yield
        finally:
            spent = time.perf_counter() - started
            self.record.timings_s[what] = self.record.timings_s.get(what, 0.0) + spent
