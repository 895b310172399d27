"""Benchmark primitives: time a callable, summarise as median / p95, compare with a baseline run in
the same process. Sections (``edgetrace bench --only NAME``) each return a list of Measurement."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np


@dataclasses.dataclass(frozen=True)
class Measurement:
    """One row of ``bench.json``: times in ``unit`` (ms unless said), ``ratio`` = median / baseline median."""

    section: str
    name: str
    median: float
    p95: float
    unit: str
    samples: int
    baseline: str | None = None
    ratio: float | None = None
    p99: float | None = None
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def time_calls(fn: Callable[[], object], *, repeat: int, warmup: int = 3) -> np.ndarray:
    """Wall time of ``repeat`` calls of ``fn`` in milliseconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeat)
    for i in range(repeat):
        start = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - start) * 1e3
    return out


def summarise(
    section: str,
    name: str,
    samples_ms: np.ndarray,
    *,
    baseline: Measurement | None = None,
    unit: str = "ms",
    note: str = "",
) -> Measurement:
    """A Measurement of ``samples_ms``; with ``baseline``, the ratio of medians (this / baseline)."""
    median = float(np.median(samples_ms))
    return Measurement(
        section=section,
        name=name,
        median=median,
        p95=float(np.percentile(samples_ms, 95)),
        p99=float(np.percentile(samples_ms, 99)),
        unit=unit,
        samples=len(samples_ms),
        baseline=baseline.name if baseline else None,
        ratio=median / baseline.median if baseline and baseline.median > 0 else None,
        note=note,
    )


def table(measurements: list[Measurement]) -> str:
    """Fixed-width table: section, name, median, p95, p99, unit, samples, ratio to the baseline."""
    head = ("section", "name", "median", "p95", "p99", "unit", "n", "× baseline")
    rows = [head] + [
        (
            m.section,
            m.name,
            f"{m.median:.4g}",
            f"{m.p95:.4g}",
            "-" if m.p99 is None else f"{m.p99:.4g}",
            m.unit,
            str(m.samples),
            "-" if m.ratio is None else f"{m.ratio:.3g} ({m.baseline})",
        )
        for m in measurements
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
