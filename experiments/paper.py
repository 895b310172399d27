"""Every experiment of the paper on the simulated rig, repeated over seeds, and a report that puts our
figures beside the paper's. Runs in process (the same policy, sim, extractor and model as the stack),
optionally in parallel worker processes.

Resumable: each run is saved as it finishes (``runs/<label>_seed<k>/``: run.json, metrics.json, then the
plot), and Table I after each seed (``offline.json``); a run whose folder lacks any of them, or was made with
other settings, is run again, so an interrupted paper picks up where it stopped."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgetrace.experiments.offline import OfflineRow, OfflineSettings, evaluate
from edgetrace.experiments.paper_targets import (
    PAPER_CIRCLE_STEPS,
    PAPER_CIRCLE_TAPS,
    PAPER_MAX_MODEL_TAPS,
    PAPER_OTHER,
    PAPER_TABLE_I,
)
from edgetrace.experiments.pool import run_all
from edgetrace.services.coordinator import presets
from edgetrace.services.coordinator.record import RECORD_JSON
from edgetrace.services.coordinator.runner import METRICS_JSON, PLOT_PNG
from edgetrace.services.coordinator.scoring import TRACKED_MAX_ERROR_MM
from edgetrace.shared.errors import EdgetraceError

OFFLINE_JSON = "offline.json"
_PNG_END = b"IEND\xaeB`\x82"  # the last chunk of every complete PNG file


@dataclass(frozen=True)
class Config:
    """One online experiment: a stimulus, a step length and taps per line."""

    group: str
    stimulus: str
    step_mm: float
    taps_per_line: int

    @property
    def label(self) -> str:
        return f"{self.stimulus}_step{self.step_mm:g}_taps{self.taps_per_line}"


CONFIGS: tuple[Config, ...] = (
    *(Config("circle_steps", "circle", s, 21) for s in (5.0, 10.0, 15.0, 20.0)),
    *(Config("circle_taps", "circle", 5.0, n) for n in (11, 6)),
    Config("flower", "flower", 5.0, 21),
    Config("flower", "flower", 10.0, 21),
    Config("objects", "brick", 10.0, 21),
    Config("objects", "banana", 10.0, 21),
)


@dataclass
class RunResult:
    label: str
    stimulus: str
    step_mm: float
    taps_per_line: int
    seed: int
    metrics: dict[str, Any]
    plot: str


def run_dir(out_root: Path | str, config: Config, seed: int) -> Path:
    """Where the run of ``config`` with ``seed`` keeps its record, metrics and plot."""
    return Path(out_root) / "runs" / f"{config.label}_seed{seed}"


def _policy(config: Config, preset: str) -> presets.Policy:
    return presets.preset(preset, step_mm=config.step_mm, taps_per_line=config.taps_per_line)


def saved_result(out_root: Path, config: Config, seed: int, preset: str) -> RunResult | None:
    """The result of a run that finished under ``out_root`` with these settings (record, metrics and plot
    all written: the plot is the last), else None: that run is still to do."""
    folder = run_dir(out_root, config, seed)
    try:
        if not (folder / PLOT_PNG).read_bytes().endswith(_PNG_END):
            return None  # cut short while the plot was written
        metrics = json.loads((folder / METRICS_JSON).read_text())
        record = json.loads((folder / RECORD_JSON).read_text())
    except (OSError, ValueError):
        return None
    wanted = json.loads(json.dumps(_policy(config, preset).as_dict()))
    if record.get("settings") != wanted or record.get("seed") != seed or not isinstance(metrics, dict):
        return None
    return RunResult(config.label, config.stimulus, config.step_mm, config.taps_per_line, seed, metrics,
                     str(folder / PLOT_PNG))


def saved_results(out_root: Path, seeds: int, preset: str,
                  configs: Iterable[Config] = CONFIGS) -> dict[tuple[str, int], RunResult]:
    """Every finished run under ``out_root`` that ``run_online`` would otherwise do, by (label, seed)."""
    found = {}
    for c in configs:
        for seed in range(seeds):
            if (result := saved_result(out_root, c, seed, preset)) is not None:
                found[(c.label, seed)] = result
    return found


def _run_item(item: tuple[Config, int, str, str]) -> RunResult:
    return run_one(*item)


def run_one(config: Config, seed: int, preset: str, out_root: str) -> RunResult:
    """One online run (top level so worker processes can call it)."""
    from edgetrace.experiments.local import run_local

    policy = _policy(config, preset)
    out = run_dir(out_root, config, seed)
    outcome = run_local(config.stimulus, policy, seed, out)
    return RunResult(config.label, config.stimulus, config.step_mm, config.taps_per_line, seed,
                     outcome.metrics.as_dict(), str(outcome.plot))


def run_online(seeds: int, preset: str, out_root: Path, jobs: int,
               configs: Iterable[Config] = CONFIGS, done: Callable[[RunResult], None] | None = None,
               saved: dict[tuple[str, int], RunResult] | None = None) -> list[RunResult]:
    """Every configuration × seed not in ``saved`` (finished earlier); all results in a stable order."""
    every = [(c, s) for c in configs for s in range(seeds)]
    saved = saved or {}
    work = [(c, s) for c, s in every if (c.label, s) not in saved]
    items = [(c, s, preset, str(out_root)) for c, s in work]
    results = [*saved.values(), *run_all(_run_item, items, jobs, done)]
    order = {(c.label, s): i for i, (c, s) in enumerate(every)}
    return sorted(results, key=lambda r: order[(r.label, r.seed)])


def rescore(out_root: Path, seeds: int, configs: Iterable[Config] = CONFIGS,
            ) -> tuple[list[RunResult], list[str]]:
    """RunResults rebuilt from the records saved under ``out_root/runs`` (scored again, plots kept), and
    the runs that have no finished record there ('label seed k')."""
    from edgetrace.services.coordinator.record import RunRecord
    from edgetrace.services.coordinator.scoring import score
    from edgetrace.sim.stimuli import load

    results, missing = [], []
    for c in configs:
        outline = np.asarray(load(c.stimulus).outline_mm, dtype=float)
        for seed in range(seeds):
            folder = run_dir(out_root, c, seed)
            try:
                record = RunRecord.load(folder)
            except (OSError, ValueError, KeyError, EdgetraceError):
                missing.append(f"{c.label} seed {seed}")
                continue
            results.append(RunResult(c.label, c.stimulus, c.step_mm, c.taps_per_line, seed,
                                     score(record, outline).as_dict(), str(folder / PLOT_PNG)))
    return results, missing


def _rows(doc: dict[str, Any]) -> dict[int, list[OfflineRow]]:
    return {int(k): [OfflineRow(**{**r, "phi_map": tuple(r["phi_map"]),
                                   "train_angles_deg": tuple(r.get("train_angles_deg", ()))}) for r in rows]
            for k, rows in doc.items()}


def load_offline(out_root: Path) -> dict[int, list[OfflineRow]]:
    """Table I rows saved by an earlier run: per seed as they finished (offline.json), else those of the
    last report (results.json); empty if none."""
    for name, key in ((OFFLINE_JSON, None), ("results.json", "offline")):
        path = out_root / name
        if path.exists():
            doc = json.loads(path.read_text())
            return _rows(doc if key is None else doc.get(key, {}))
    return {}


def run_offline(seeds: int, labels: str = "known", out_root: Path | None = None,
                done: Callable[[int], None] | None = None) -> dict[int, list[OfflineRow]]:
    """Table I for each seed, the training lines labelled as ``labels`` says (offline.Labels); with
    ``out_root``, seeds saved there by an earlier run (same labels) are kept and each new one is saved."""
    kept = load_offline(out_root) if out_root is not None and (out_root / OFFLINE_JSON).exists() else {}
    rows = {s: r for s, r in kept.items() if s < seeds and r and r[0].labels == labels}
    for seed in range(seeds):
        if seed not in rows:
            rows[seed] = evaluate(OfflineSettings(seed=seed, labels=labels))
            if out_root is not None:
                _save_offline(out_root, rows)
        if done:
            done(seed)
    return dict(sorted(rows.items()))


def _save_offline(out_root: Path, rows: dict[int, list[OfflineRow]]) -> None:
    """offline.json, replaced atomically so an interruption leaves the previous one whole."""
    tmp = out_root / (OFFLINE_JSON + ".tmp")
    doc = {str(k): [r.as_dict() for r in v] for k, v in sorted(rows.items())}
    tmp.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")
    tmp.replace(out_root / OFFLINE_JSON)


# ------------------------------------------------------------------------------------------ summaries
@dataclass
class Summary:
    """One configuration over its seeds."""

    label: str
    runs: int
    completed: int
    tracked: int
    mean_error_mm: float
    sd_error_mm: float
    lines_added_mean: float
    taps_in_model_mean: float
    taps_in_model_max: int
    taps_total_mean: float
    wall_s_mean: float


def summarise(results: list[RunResult]) -> dict[str, Summary]:
    """Per configuration: success count, and the means over seeds of each run's figures."""
    by: dict[str, list[RunResult]] = {}
    for r in results:
        by.setdefault(r.label, []).append(r)
    return {label: _summary(label, runs) for label, runs in by.items()}


def _summary(label: str, runs: list[RunResult]) -> Summary:
    m = [r.metrics for r in runs]
    done = [x for x in m if x.get("tracked")]

    def avg(key: str, rows: list[dict[str, Any]]) -> float:
        vals = [float(x[key]) for x in rows if x.get(key) is not None]
        return float(np.mean(vals)) if vals else math.nan

    return Summary(label=label, runs=len(m), completed=sum(bool(x["completed"]) for x in m),
                   tracked=len(done), mean_error_mm=avg("mean_error_mm", done),
                   sd_error_mm=avg("sd_error_mm", done), lines_added_mean=avg("lines_added", m),
                   taps_in_model_mean=avg("taps_in_model", m),
                   taps_in_model_max=max(int(x["taps_in_model"]) for x in m),
                   taps_total_mean=avg("taps_total", m), wall_s_mean=avg("wall_s", m))


def offline_mean(offline: dict[int, list[OfflineRow]]) -> list[dict[str, Any]]:
    """Table I averaged over seeds (anomaly counts summed per seed, then averaged)."""
    rows = []
    for i, first in enumerate(next(iter(offline.values()))):
        per = [rows_[i] for rows_ in offline.values()]
        keys = ("r_error_mean_mm", "r_error_sd_mm", "phi_error_mean", "phi_error_sd", "anomalies_r",
                "anomalies_phi")
        rows.append({"lines": first.lines, "seeds": len(per), "test_taps": first.test_taps,
                     "labels": first.labels, "train_angles_deg": list(first.train_angles_deg),
                     **{k: float(np.mean([getattr(p, k) for p in per])) for k in keys},
                     "r_error_mean_mm_worst": float(max(p.r_error_mean_mm for p in per))})
    return rows


# ------------------------------------------------------------------------------------------ report
def write_report(out: Path, seeds: int, preset: str, offline: dict[int, list[OfflineRow]],
                 results: list[RunResult], command: str, missing: list[str] | None = None) -> Path:
    """DIR/REPORT.md and DIR/results.json; ``missing`` runs (not done yet) are named at the top."""
    summaries = summarise(results)
    table_i = offline_mean(offline) if offline else []
    doc = {"seeds": seeds, "preset": preset, "command": command, "missing": list(missing or []),
           "offline": {str(k): [r.as_dict() for r in v] for k, v in offline.items()},
           "offline_mean": table_i, "summaries": {k: asdict(v) for k, v in summaries.items()},
           "runs": [asdict(r) for r in results]}
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=_plain) + "\n")
    text = _report_text(seeds, preset, table_i, summaries, results, command)
    if missing:
        text = _missing_note(missing, len(results) + len(missing)) + text
    path = out / "REPORT.md"
    path.write_text(text)
    return path


def _missing_note(missing: list[str], total: int) -> str:
    """The warning an incomplete report opens with: what is missing and how to finish it."""
    names = ", ".join(missing[:12]) + (f", … ({len(missing) - 12} more)" if len(missing) > 12 else "")
    return (f"> **Incomplete: {len(missing)} of {total} runs have no finished record yet** ({names}). "
            "The figures below cover the others only; run the same `edgetrace paper` command again "
            "(`make paper`) to do the missing runs — the finished ones are kept.\n\n")


def _report_text(seeds: int, preset: str, table_i: list[dict[str, Any]], s: dict[str, Summary],
                 results: list[RunResult], command: str) -> str:
    out = [f"# edgetrace against the paper ({seeds} seeds per configuration, policy preset '{preset}')", "",
           f"Produced by `{command}`. Figures in brackets are **the paper's** (Stone, Lepora, Barton), "
           "copied from `experiments/paper_targets.py`; everything else was measured by this run on the "
           "simulated rig.", ""]
    if table_i:
        out += ["## Table I — offline: model from N lines, tested over r −10…10 mm, angle −45…45°", "",
                "| lines | r error mean (mm) | r SD | φ error mean | φ SD | anomalies r | anomalies φ |",
                "|---|---|---|---|---|---|---|"]
        for row in table_i:
            p = PAPER_TABLE_I.get(int(row["lines"]))
            vals = [row["r_error_mean_mm"], row["r_error_sd_mm"], row["phi_error_mean"], row["phi_error_sd"],
                    row["anomalies_r"], row["anomalies_phi"]]
            fmt = ["{:.2f}", "{:.2f}", "{:.2f}", "{:.2f}", "{:.1f}", "{:.1f}"]
            cells = [f.format(v) + (f" ({p[i]})" if p else "") for i, (f, v) in enumerate(zip(fmt, vals,
                                                                                                strict=True))]
            out.append(f"| {int(row['lines'])} | " + " | ".join(cells) + " |")
        out += ["", f"Means over {seeds} seeds of {int(table_i[0]['test_taps'])} test taps each. φ is read "
                "through the least-squares affine map from predicted φ to angle/45°×2 (φ's sign, offset and "
                "scale are arbitrary); errors are mean and SD of |error| excluding anomalies "
                "(|r̂| > 12 mm, |φ| > 3).", "",
                f"Training lines labelled by **{table_i[0]['labels']}** r "
                + ("(each tap's known offset from the edge, as in the paper's offline dataset; φ latent, "
                   "found per line)" if table_i[0]["labels"] == "known" else
                   "(the dissimilarity minimum, as online)")
                + "; training angles: " + "; ".join(
                    f"{int(row['lines'])} line(s): " + ", ".join(f"{a:g}°" for a in row["train_angles_deg"])
                    for row in table_i) + ". `edgetrace offline --labels dissimilarity` gives the other "
                "labelling.", ""]
    out += _online_table("## Table II — circle, 21 taps per line, by step length", s,
                         [(f"circle_step{k:g}_taps21", f"{k:g} mm", v[:2], v[2]) for k, v in
                          PAPER_CIRCLE_STEPS.items()], "step")
    out += _online_table("## Table III — circle, 5 mm step, by taps per line", s,
                         [(f"circle_step5_taps{k}", str(k), v, None) for k, v in PAPER_CIRCLE_TAPS.items()],
                         "taps per line")
    other = [(c, PAPER_OTHER.get(c.split("_")[0], "")) for c in s if not c.startswith("circle")]
    out += ["## Flower, foam brick, banana", "",
            "| configuration | completed / tracked | mean error (mm) | SD (mm) | lines added "
            "| model taps (mean / max) | paper |",
            "|---|---|---|---|---|---|---|"]
    for label, paper in other:
        x = s[label]
        out.append(f"| {label} | {x.completed}/{x.runs} / {x.tracked}/{x.runs} | {_f(x.mean_error_mm)} | "
                   f"{_f(x.sd_error_mm)} | "
                   f"{x.lines_added_mean:.1f} | {x.taps_in_model_mean:.0f} / {x.taps_in_model_max} | "
                   f"{paper} |")
    if any(label.startswith("banana") for label in s):
        out += ["", "The simulated banana's inner side is rounded and its ends slope down: there the tap "
                "least dissimilar to the sharp-edged reference lies inside the footprint outline the truth "
                "gives, so the banana's edge estimates read inside it (see the plots); the paper scored no "
                "banana and shows its trace over an approximate photograph."]
    worst = max((int(r.metrics["taps_in_model"]) for r in results), default=0)
    ok = sum(x.completed for x in s.values())
    tracked = sum(x.tracked for x in s.values())
    total = sum(x.runs for x in s.values())
    out += ["", "## Overall", "",
            f"- Runs completed (the policy's stop rule): {ok}/{total}; tracked (completed, and every edge "
            f"estimate within {TRACKED_MAX_ERROR_MM:g} mm of the true outline): {tracked}/{total}.",
            f"- Most taps in any model: {worst} (paper's worst case: {PAPER_MAX_MODEL_TAPS}).",
            f"- Mean wall time per run: {_f(_mean([r.metrics['wall_s'] for r in results]))} s "
            "(in process).",
            "", "## Runs that did not track the edge all the way round", ""]
    failed = [r for r in results if not r.metrics.get("tracked")]
    out += [f"- {r.label} seed {r.seed}: {_why(r.metrics)}" for r in failed] or ["- none"]
    out += ["", "Plots: `runs/<configuration>_seed<k>/run.png`; records beside them "
            "(run.json + taps.npz).", ""]
    return "\n".join(out)


Row = tuple[str, str, tuple[float, float], int | None]


def _online_table(title: str, s: dict[str, Summary], rows: list[Row], what: str) -> list[str]:
    out = [title, "",
           f"| {what} | completed / tracked | mean error (mm) | SD (mm) | lines added "
           "| model taps (mean / max) |",
           "|---|---|---|---|---|---|"]
    for label, name, (pm, psd), plines in rows:
        if label not in s:
            continue
        x = s[label]
        lines = f"{x.lines_added_mean:.1f}" + (f" ({plines})" if plines is not None else "")
        out.append(f"| {name} | {x.completed}/{x.runs} / {x.tracked}/{x.runs} | "
                   f"{_f(x.mean_error_mm)} ({pm}) | {_f(x.sd_error_mm)} ({psd}) | {lines} | "
                   f"{x.taps_in_model_mean:.0f} / {x.taps_in_model_max} |")
    return [*out, "", "Errors: mean over tracked runs of each run's mean (and SD) shortest distance from "
            "its edge estimates to the true outline.", ""]


def _why(m: dict[str, Any]) -> str:
    if not m["completed"]:
        return m["reason"]
    return f"completed, but its worst edge estimate was {m['max_error_mm']:.1f} mm off the outline"


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def _f(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.2f}"


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    raise TypeError(type(v).__name__)
