"""Scoring a run against the true outline: the paper's metric (shortest distance from each edge estimate
to the true edge, mean and SD), the trace's offset from the edge, and the data-efficiency counts."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from edgetrace.services.coordinator.geometry import signed_distances_to_outline
from edgetrace.services.coordinator.record import RunRecord

TRACKED_MAX_ERROR_MM = 5.0


@dataclass(frozen=True)
class Metrics:
    """``completed``: the policy's own stop rule fired (back within a step of the start). ``tracked``:
    completed and every edge estimate within TRACKED_MAX_ERROR_MM of the true outline — a trace that got
    lost and wandered back to the start completes but does not track (None without a truth).
    ``offset_mm``: the median signed distance of the edge estimates from the outline (+ outside), the part
    of the error a trace carries all round (None without a truth; absent from records scored before it)."""

    completed: bool
    tracked: bool | None
    reason: str
    mean_error_mm: float | None
    sd_error_mm: float | None
    max_error_mm: float | None
    edges: int
    taps_total: int
    taps_in_model: int
    lines_added: int
    lines_taken: int
    steps: int
    wall_s: float
    offset_mm: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def score(record: RunRecord, outline_mm: np.ndarray | None) -> Metrics:
    """Metrics of ``record``; the error figures are None without a true outline (the real rig)."""
    mean = sd = worst = offset = None
    points = record.edge_points()
    if outline_mm is not None and len(points):
        signed = signed_distances_to_outline(points, outline_mm)
        dist = np.abs(signed)
        mean, sd, worst = float(dist.mean()), float(dist.std()), float(dist.max())
        offset = float(np.median(signed))
    tracked = None if worst is None else bool(record.completed and worst <= TRACKED_MAX_ERROR_MM)
    return Metrics(completed=record.completed, tracked=tracked, reason=record.reason, mean_error_mm=mean,
                   sd_error_mm=sd,
                   max_error_mm=worst, edges=len(points), taps_total=len(record.taps),
                   taps_in_model=record.taps_in_model, lines_added=record.lines_added,
                   lines_taken=len(record.lines), steps=record.steps, wall_s=round(record.wall_s, 3),
                   offset_mm=offset)


def format_table(metrics: Metrics) -> str:
    """The metrics as a two-column text table for the terminal."""
    rows = [(k, _fmt(v)) for k, v in metrics.as_dict().items()]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if not math.isfinite(value) else f"{value:.3f}"
    return "—" if value is None else str(value)
