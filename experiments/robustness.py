"""The robustness benchmark: seeded draws of (sensor, shape, seed) from the sim's families — sensors and
shapes nobody tuned the policy on — traced by each preset side by side, scored, and summarised.

A draw fixes the pin jitter (paper-level ≈ 1 px, or twice that) and draws everything else: the TacTip
(edgetrace.sim.sensor.draw: pin count, camera, distortion, frames, magnitudes, creep, robot error) and the
shape (edgetrace.sim.shapes: smooth stars and polygons with 60°–160° corners, concave stretches, rounded and
soft edges, starts at a vertex, mid-edge or in a concave stretch).
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgetrace.experiments.local import run_local
from edgetrace.experiments.pool import run_all
from edgetrace.services.coordinator.geometry import signed_distances_to_outline
from edgetrace.services.coordinator.presets import PresetName, preset
from edgetrace.services.coordinator.record import CollectedLine, RunRecord
from edgetrace.services.coordinator.scoring import score

PAPER_NOISE_PX = 1.0
WORST_SHOWN = 5


@dataclass(frozen=True)
class Draw:
    """One benchmark case: a sensor seed, a shape spec, the run's noise seed, and the pin jitter;
    ``repeat`` > 0 is the same sensor and shape traced again with another noise seed."""

    index: int
    sensor_seed: int
    shape: str
    seed: int
    pin_jitter_px: float
    repeat: int = 0

    @property
    def label(self) -> str:
        again = f"_s{self.repeat}" if self.repeat else ""
        return f"d{self.index:03d}_j{self.pin_jitter_px:g}{again}"


@dataclass
class Result:
    """One run of one draw with one preset, as the report needs it."""

    draw: Draw
    preset: str
    completed: bool
    tracked: bool
    mean_error_mm: float | None
    max_error_mm: float | None
    taps_in_model: int
    taps_total: int
    taps_per_mm: float
    lines_added: int
    wall_s: float
    sensor: str
    pins: int
    reason: str
    plot: str
    family: str = ""
    start: str = ""
    restarted: bool = False
    offset_mm: float | None = None
    start_off_mm: float | None = None
    """A restarted trace's new start: its signed distance from the true outline (mm, + outside)."""
    line_errors: list[tuple[str, float]] = field(default_factory=list)
    """Each line of the scored trace that gave an edge: its kind (``line_kind``) and its edge's signed
    distance from the true outline (mm, + outside)."""
    reused_from: str = ""
    """The results.json this run was read back from (``--reuse``), "" if this benchmark traced it."""

    @property
    def ok(self) -> bool:
        """Completed and tracked: a trace that closes its loop across the object's top is a failure."""
        return self.completed and self.tracked


def draws(count: int, pin_jitter_px: float, first: int = 0, seed: int = 2026, seeds: int = 1) -> list[Draw]:
    """``count`` draws, reproducible from ``seed``; draw k is the same whatever ``count`` is. With
    ``seeds`` > 1 each is traced that many times, the first with its own noise seed, the others with
    seeds drawn from it (so a draw's outcome is not decided by one unlucky path)."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1; got {seeds} instead")
    out = []
    for k in range(first, first + count):
        rng = np.random.default_rng(np.random.SeedSequence([seed, k, round(pin_jitter_px * 1000)]))
        sensor_seed, shape_seed, run_seed = (int(v) for v in rng.integers(2**31, size=3))
        more = np.random.default_rng(run_seed).integers(2**31, size=seeds - 1)
        for repeat, noise_seed in enumerate([run_seed, *(int(v) for v in more)]):
            out.append(Draw(index=k, sensor_seed=sensor_seed, shape=f"shape:{shape_seed}", seed=noise_seed,
                            pin_jitter_px=pin_jitter_px, repeat=repeat))
    return out


def sensor_of(draw: Draw) -> Any:
    from edgetrace.sim import sensor

    return sensor.draw(draw.sensor_seed, pin_jitter_px=draw.pin_jitter_px)


def run_one(job: tuple[Draw, str, str]) -> Result:
    """One draw with one preset, in this process (top level so worker processes can call it); a run an
    earlier, interrupted benchmark finished (its metrics and plot saved) is read back, not redone."""
    draw, name, out_root = job
    from edgetrace.sim import shapes

    profile = sensor_of(draw)
    stimulus = shapes.load(draw.shape)
    out = run_dir(Path(out_root), draw, name)
    outline = np.asarray(stimulus.outline_mm, dtype=float)
    perimeter = _perimeter(outline)
    if (out / "metrics.json").exists() and (out / "run.png").exists():  # done by an earlier, cut run
        record = RunRecord.load(out)
        m = score(record, outline)
        wall, plot = m.wall_s, out / "run.png"
    else:
        started = time.perf_counter()
        outcome = run_local(stimulus, preset(name), draw.seed, out, sensor=profile)
        record, m = outcome.record, outcome.metrics
        wall, plot = round(time.perf_counter() - started, 2), outcome.plot
    return Result(draw=draw, preset=name, completed=m.completed, tracked=bool(m.tracked),
                  mean_error_mm=m.mean_error_mm, max_error_mm=m.max_error_mm, taps_in_model=m.taps_in_model,
                  taps_total=m.taps_total, taps_per_mm=m.taps_total / perimeter, lines_added=m.lines_added,
                  wall_s=wall, sensor=profile.name, pins=profile.pins, reason=m.reason, plot=str(plot),
                  family=str(stimulus.info.get("family", "")), start=str(stimulus.info.get("start", "")),
                  restarted=started_elsewhere(record), offset_mm=m.offset_mm,
                  start_off_mm=start_off(record, outline), line_errors=line_errors(record, outline))


def run_dir(out_root: Path, draw: Draw, name: str) -> Path:
    """Where a run of the benchmark keeps its record, metrics and picture."""
    return out_root / "runs" / f"{draw.label}_{name}"


LINE_KINDS = ("bootstrap", "added", "explained")


def line_kind(line: CollectedLine) -> str | None:
    """What a line of the trace was, for the report: the bootstrap line; one added to the model; one the
    model already explained (bracketed, not added: its labelled edge was used); None for one that did not
    cross the edge (its "edge" is an end or a level crossing) or a line beside a corner (those of a
    restart that happened are kept with the trace before it)."""
    if line.phase == "bootstrap_line":
        return "bootstrap"
    if line.phase != "line" or not line.bracketed:
        return None
    return "added" if line.added else "explained"


def line_errors(record: RunRecord, outline: np.ndarray) -> list[tuple[str, float]]:
    """Each crossing line's edge (centre + edge along its direction) against the true outline."""
    kinds = [(line, kind) for line in record.lines if (kind := line_kind(line)) is not None]
    if not kinds:
        return []
    points = np.array([np.asarray(line.centre) + line.edge_mm * np.asarray(line.direction)
                       for line, _ in kinds])
    signed = signed_distances_to_outline(points, outline)
    return [(kind, float(e)) for (_, kind), e in zip(kinds, signed, strict=True)]


def started_elsewhere(record: RunRecord) -> bool:
    """Whether the trace scored started somewhere other than where the run first started (a rule started
    it again beside a corner and it stayed there)."""
    return bool(record.restarts) and tuple(record.start) != tuple(record.restarts[0]["start"])


def start_off(record: RunRecord, outline: np.ndarray) -> float | None:
    """How far off the true outline a rule started the trace again (None if it did not): the error of
    the new start alone, whatever the trace did from there."""
    if not started_elsewhere(record):
        return None
    return float(signed_distances_to_outline(np.array([record.start[:2]], dtype=float), outline)[0])


def _perimeter(outline: np.ndarray) -> float:
    return float(np.hypot(*(np.roll(outline, -1, axis=0) - outline).T).sum())


def run(cases: Sequence[Draw], presets: Sequence[str], out_root: Path, jobs: int,
        done: Callable[[Result], None] | None = None,
        kept: Mapping[tuple[str, str], Result] | None = None) -> list[Result]:
    """Every draw with every preset (the presets of one draw side by side in the results); the runs in
    ``kept``, by (draw label, preset), are taken as they are instead of traced. When some are kept, the
    others are traced afresh: a run this directory already holds is not read back."""
    kept = kept or {}
    asked = [(d, p) for d in cases for p in presets]
    work = [(d, p, str(out_root)) for d, p in asked if (d.label, p) not in kept]
    if kept:
        for d, p, _ in work:
            shutil.rmtree(run_dir(out_root, d, p), ignore_errors=True)
    traced = {(r.draw.label, r.preset): r for r in run_all(run_one, work, jobs, done)}
    return [kept.get((d.label, p)) or traced[(d.label, p)] for d, p in asked]


@dataclass(frozen=True)
class Aggregate:
    """One preset at one noise level over its draws."""

    preset: str
    pin_jitter_px: float
    runs: int
    ok: int
    completed: int
    median_mean_error_mm: float | None
    p95_taps_in_model: float
    max_taps_in_model: int
    median_taps_per_mm: float
    median_wall_s: float

    @property
    def ok_percent(self) -> float:
        return 100.0 * self.ok / self.runs if self.runs else math.nan


def aggregate(results: Iterable[Result]) -> list[Aggregate]:
    """Per preset and pin jitter: how many runs completed and tracked, and the medians and tails."""
    groups: dict[tuple[str, float], list[Result]] = {}
    for r in results:
        groups.setdefault((r.preset, r.draw.pin_jitter_px), []).append(r)
    out = []
    for (name, jitter), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        errors = [r.mean_error_mm for r in rs if r.mean_error_mm is not None]
        model = np.array([r.taps_in_model for r in rs], dtype=float)
        out.append(Aggregate(
            preset=name, pin_jitter_px=jitter, runs=len(rs), ok=sum(r.ok for r in rs),
            completed=sum(r.completed for r in rs),
            median_mean_error_mm=float(np.median(errors)) if errors else None,
            p95_taps_in_model=float(np.percentile(model, 95)), max_taps_in_model=int(model.max()),
            median_taps_per_mm=float(np.median([r.taps_per_mm for r in rs])),
            median_wall_s=float(np.median([r.wall_s for r in rs]))))
    return out


@dataclass(frozen=True)
class StartKind:
    """One preset at one noise level, over the draws of one shape family started one way."""

    preset: str
    pin_jitter_px: float
    family: str
    start: str
    restarted: bool
    runs: int
    ok: int
    median_mean_error_mm: float | None
    median_offset_mm: float | None
    median_abs_offset_mm: float | None
    median_abs_start_off_mm: float | None = None
    """Over every run of a restarted kind, OK or not: how far off the outline the new start was."""


def by_start(results: Iterable[Result]) -> list[StartKind]:
    """Where the error comes from: per kind of start, how many runs stayed on the edge and, over those,
    the median mean error and the median offset (most of a trace's error is an offset set at its start)."""
    groups: dict[tuple[str, float, str, str, bool], list[Result]] = {}
    for r in results:
        groups.setdefault((r.preset, r.draw.pin_jitter_px, r.family, r.start, r.restarted), []).append(r)
    out = []
    for (name, jitter, family, start, restarted), rs in sorted(groups.items(), key=lambda kv: (
            kv[0][1], kv[0][0], kv[0][2], kv[0][3], kv[0][4])):
        ok = [r for r in rs if r.ok]
        errors = [r.mean_error_mm for r in ok if r.mean_error_mm is not None]
        offsets = [r.offset_mm for r in ok if r.offset_mm is not None]
        starts = [abs(r.start_off_mm) for r in rs if r.start_off_mm is not None]
        out.append(StartKind(
            preset=name, pin_jitter_px=jitter, family=family, start=start, restarted=restarted, runs=len(rs),
            ok=len(ok), median_mean_error_mm=_median(errors), median_offset_mm=_median(offsets),
            median_abs_offset_mm=_median([abs(o) for o in offsets]), median_abs_start_off_mm=_median(starts)))
    return out


@dataclass(frozen=True)
class LineAccuracy:
    """One preset at one noise level, over every line of one kind in its scored traces."""

    preset: str
    pin_jitter_px: float
    kind: str
    lines: int
    median_abs_error_mm: float
    p90_abs_error_mm: float
    over_2mm: int


def line_accuracy(results: Iterable[Result]) -> list[LineAccuracy]:
    """How far each kind of line put the edge from the true outline (a line's edge is what the model
    learns r = 0 from, or, when the model fails, the trace's estimate)."""
    groups: dict[tuple[str, float, str], list[float]] = {}
    for r in results:
        for kind, error in r.line_errors:
            groups.setdefault((r.preset, r.draw.pin_jitter_px, kind), []).append(abs(error))
    order = {k: i for i, k in enumerate(LINE_KINDS)}
    return [LineAccuracy(name, jitter, kind, len(e), float(np.median(e)), float(np.percentile(e, 90)),
                         int(np.sum(np.asarray(e) > 2.0)))
            for (name, jitter, kind), e in sorted(groups.items(), key=lambda kv: (
                kv[0][1], kv[0][0], order.get(kv[0][2], len(order))))]


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


def worst(results: Iterable[Result], count: int = WORST_SHOWN) -> list[Result]:
    """The runs that went worst: failures first, then by their largest error."""
    def badness(r: Result) -> tuple[int, float]:
        return (0 if not r.ok else 1, -(r.max_error_mm if r.max_error_mm is not None else math.inf))
    return sorted(results, key=badness)[:count]


def _mm(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _signed(v: float | None) -> str:
    return "—" if v is None else f"{v:+.2f}"


def _section(title: str, intro: str, columns: Sequence[str], rows: Iterable[str]) -> list[str]:
    """A report section: its heading, a paragraph, and a table of ``rows`` (already formatted)."""
    return ["", f"## {title}", "", intro, "", "| " + " | ".join(columns) + " |",
            "|" + "---|" * len(columns), *rows]


def _start_table(results: list[Result]) -> list[str]:
    return _section(
        "Where the error comes from",
        "Most traces that stay on the edge keep a nearly constant offset from it, set where they started. "
        "Per kind of start: the runs, how many were OK, and over the OK runs the median of their mean errors "
        "and of their offsets (the median signed distance of a run's edge estimates, + outside). *Started "
        "again*: a rule restarted the trace beside a corner; *new start off*: over all those runs, OK or "
        "not, how far from the true outline the new start was (the rule's own error, before any tracing).",
        ["preset", "pin jitter (px)", "shape", "start", "started again", "runs", "OK",
         "median mean error (mm)", "median offset (mm)", r"median \|offset\| (mm)",
         r"median \|new start off\| (mm)"],
        (f"| {k.preset} | {k.pin_jitter_px:g} | {k.family} | {k.start} | {'yes' if k.restarted else 'no'} | "
         f"{k.runs} | {k.ok} | {_mm(k.median_mean_error_mm)} | {_signed(k.median_offset_mm)} | "
         f"{_mm(k.median_abs_offset_mm)} | {_mm(k.median_abs_start_off_mm)} |" for k in by_start(results)))


def _line_table(results: list[Result]) -> list[str]:
    return _section(
        "How good the lines are",
        "Every line of the scored traces that crossed the edge, by kind: where its dissimilarity to the "
        "reference tap put the edge, against the true outline. *Added*: a line the trace took where the "
        "model could not localise, given to the model, which learns r = 0 there; *explained*: the model "
        "already predicted it, so its edge was used and it was not added.",
        ["preset", "pin jitter (px)", "line", "lines", r"median \|error\| (mm)", "90th percentile (mm)",
         "over 2 mm"],
        (f"| {a.preset} | {a.pin_jitter_px:g} | {a.kind} | {a.lines} | {a.median_abs_error_mm:.2f} | "
         f"{a.p90_abs_error_mm:.2f} | {a.over_2mm} |" for a in line_accuracy(results)))


def _draw_count(results: list[Result]) -> int:
    return len({(r.draw.index, r.draw.pin_jitter_px) for r in results})


def _reuse_said(results: list[Result]) -> list[str]:
    """Which runs this benchmark traced and which it read back (``--reuse``), if it read any back."""
    sources = sorted({r.reused_from for r in results if r.reused_from})
    if not sources:
        return []
    traced = [f"{r.draw.label} {r.preset}" for r in results if not r.reused_from]
    named = f": {', '.join(traced)}" if 0 < len(traced) <= 30 else ""
    back = len(results) - len(traced)
    return ["", f"Of these {len(results)} runs, {len(traced)} {'was' if len(traced) == 1 else 'were'} traced "
            f"by this command{named}. The other {back} {'was' if back == 1 else 'were'} read back from "
            f"{', '.join(f'`{s}`' for s in sources)}, as an earlier benchmark traced them: they stand for "
            "this code only where it cannot reach them."]


def _seeds_said(results: list[Result]) -> str:
    seeds = 1 + max((r.draw.repeat for r in results), default=0)
    return f", {seeds} times each with its own noise seed" if seeds > 1 else ""


@dataclass(frozen=True)
class DrawOutcome:
    """One preset at one noise level: over its draws, how many were OK in every seed, some, or none."""

    preset: str
    pin_jitter_px: float
    draws: int
    every: int
    some: int
    none: int


def by_draw(results: Iterable[Result]) -> list[DrawOutcome]:
    """Whether a draw's outcome depends on its noise seed: the draws OK in every, some or none of theirs."""
    oks: dict[tuple[str, float], dict[int, list[bool]]] = {}
    for r in results:
        oks.setdefault((r.preset, r.draw.pin_jitter_px), {}).setdefault(r.draw.index, []).append(r.ok)
    out = []
    for (name, jitter), per in sorted(oks.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        every = sum(all(v) for v in per.values())
        none = sum(not any(v) for v in per.values())
        out.append(DrawOutcome(name, jitter, len(per), every, len(per) - every - none, none))
    return out


def _seed_table(results: list[Result]) -> list[str]:
    return _section(
        "Does the seed decide?",
        "Each draw was traced with several noise seeds. A draw OK in some seeds and not others failed by "
        "an unlucky path, not by its sensor and shape alone.",
        ["preset", "pin jitter (px)", "draws", "OK in every seed", "in some", "in none"],
        (f"| {d.preset} | {d.pin_jitter_px:g} | {d.draws} | {d.every} | {d.some} | {d.none} |"
         for d in by_draw(results)))


def report(out_root: Path, results: list[Result], command: str) -> Path:
    """REPORT.md (aggregates, the worst runs as pictures, every run) and results.json under ``out_root``."""
    out_root.mkdir(parents=True, exist_ok=True)
    aggs = aggregate(results)
    lines = ["# Robustness: sensors and shapes the policy was never tuned on", "",
             f"Produced by `{command}`: {_draw_count(results)} draws of (sensor, shape, seed) from "
             "the sim's families (sim/sensor.py, sim/shapes.py), each traced by every preset"
             f"{_seeds_said(results)}. *OK* = "
             "completed **and** tracked (every edge estimate within 5 mm of the true outline): a trace "
             "that closes its loop off the edge is a failure.", *_reuse_said(results), "",
             "| preset | pin jitter (px) | runs | OK | completed | median of mean errors (mm) | "
             "model taps p95 / max | taps per mm (median) | wall s (median) |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {a.preset} | {a.pin_jitter_px:g} | {a.runs} | {a.ok} ({a.ok_percent:.0f} %) | "
              f"{a.completed} | {_mm(a.median_mean_error_mm)} | {a.p95_taps_in_model:.0f} / "
              f"{a.max_taps_in_model} | {a.median_taps_per_mm:.2f} | {a.median_wall_s:.1f} |" for a in aggs]
    lines += _start_table(results)
    lines += _line_table(results)
    if max((r.draw.repeat for r in results), default=0):
        lines += _seed_table(results)
    lines += ["", "## The worst runs", ""]
    shown = out_root / "worst"
    shown.mkdir(exist_ok=True)
    for r in worst(results):
        picture = shown / f"{r.draw.label}_{r.preset}.png"
        if Path(r.plot).exists() and Path(r.plot).resolve() != picture.resolve():
            shutil.copyfile(r.plot, picture)
        lines += [f"**{r.draw.label} {r.preset}** — {r.draw.shape}, sensor {r.sensor} ({r.pins} pins), "
                  f"seed {r.draw.seed}: {'OK' if r.ok else 'FAILED'}, mean {_mm(r.mean_error_mm)} mm, max "
                  f"{_mm(r.max_error_mm)} mm, {r.taps_in_model} model taps. {r.reason}", "",
                  f"![{r.draw.label} {r.preset}](worst/{picture.name})" if picture.exists() else
                  f"(No picture: the run was read back from {r.reused_from}, which kept none.)", ""]
    lines += ["## Every run", "", "| draw | shape | sensor | pins | preset | OK | mean / max error (mm) | "
              "model taps | taps | taps/mm | s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r.draw.label} | {r.draw.shape} | {r.sensor} | {r.pins} | {r.preset} | "
              f"{'yes' if r.ok else 'NO'} | {_mm(r.mean_error_mm)} / {_mm(r.max_error_mm)} | "
              f"{r.taps_in_model} | {r.taps_total} | {r.taps_per_mm:.2f} | {r.wall_s:.0f} |" for r in results]
    path = out_root / "REPORT.md"
    path.write_text("\n".join(lines) + "\n")
    doc = {"command": command, "aggregates": [{**asdict(a), "ok_percent": a.ok_percent} for a in aggs],
           "runs": [{**asdict(r), "ok": r.ok} for r in results]}
    (out_root / "results.json").write_text(json.dumps(doc, indent=1))
    return path


PRESETS = tuple(str(p) for p in (PresetName.IMPROVED, PresetName.PAPER))
