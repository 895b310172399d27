"""Pin extraction across the sim's sensor family (issue 11): for each drawn sensor, a neutral frame, taps
at contact depths across the tap-depth range and one in free space, run through the real extractor
(services/pins: detect, track, register), scored against the sim's true pin positions.

    python -m edgetrace.experiments.pins_family --seeds 0:200 \
        --extra 1452951065,1446976552,1729685080 --jitter 1 2

Per sensor: taps that would fail with TooFewPins at the default floor (or fail otherwise), the fewest
detections and tracked pins per frame against the true count, the tracked displacement error (each
frame against the tap's first, vs the sim's true displacement; median, p95, max px), the taxel error (the
extractor's output at its peak frame, filled pins and shake removal included) and the pin-frames
mis-assigned (tracked more than half the pin's rest spacing from its true place). The extractor runs with
``min_pins=1`` so every frame is measured; the default floor's verdict is computed from the same counts
(TrackSettings.min_pins_for, the rule TapTrack.add applies).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

STIMULUS = "circle"
RUN_SEED = 3
# (x mm across the edge: the object is on -x, free space on +x; tap depth mm); theta drawn per tap
TAPS: tuple[tuple[float, float], ...] = (
    (25.0, 4.0),   # free space: the pins only jitter
    (-10.0, 1.0), (-4.0, 2.0), (-1.0, 4.0), (0.5, 4.0), (2.0, 6.0), (-6.0, 8.0),
)


@dataclasses.dataclass
class SensorScore:
    """One sensor's figures (see the module docstring); ``errors`` holds each failed tap's message."""

    seed: int
    jitter_px: float
    pins: int
    size: str
    frames: int
    taps: int = 0
    too_few: int = 0
    errors: list[str] = dataclasses.field(default_factory=list)
    fewest_detected: int = 0
    fewest_tracked: int = 0
    disp_median: float = float("nan")
    disp_p95: float = float("nan")
    disp_max: float = float("nan")
    taxel_p95: float = float("nan")
    taxel_max: float = float("nan")
    misassigned: int = 0
    ms_per_frame: float = 0.0

    @property
    def name(self) -> str:
        return f"random:{self.seed}"

    def badness(self) -> tuple[float, ...]:
        """Sort key, worst first: failures, then mis-assignments, then the tail of the error."""
        tail = self.disp_max if np.isfinite(self.disp_max) else 1e9
        return (-(self.too_few + len(self.errors)), -self.misassigned, -tail)


@dataclasses.dataclass
class Pooled:
    """Error magnitudes (px) pooled over sensors, for the aggregate."""

    disp: list[np.ndarray] = dataclasses.field(default_factory=list)
    taxel: list[np.ndarray] = dataclasses.field(default_factory=list)


def _poses(rng: np.random.Generator) -> list[tuple[Any, float]]:
    from edgetrace.shared.rig_messages import Pose

    return [(Pose(x_mm=x, y_mm=float(rng.uniform(-3, 3)), theta_rad=float(rng.uniform(-0.8, 0.8))), depth)
            for x, depth in TAPS]


def score_sensor(job: tuple[int, float]) -> tuple[SensorScore, np.ndarray, np.ndarray]:
    """Score one sensor (seed, pin jitter px); also return its pooled displacement and taxel errors."""
    from edgetrace.services.pins.extract import TapExtractor
    from edgetrace.services.pins.settings import TrackSettings
    from edgetrace.services.pins.tracker import assign
    from edgetrace.shared.errors import EdgetraceError
    from edgetrace.sim import sensor
    from edgetrace.sim.rig import SimRig

    seed, jitter = job
    profile = sensor.draw(seed, pin_jitter_px=jitter)
    im = profile.imaging
    score = SensorScore(seed=seed, jitter_px=jitter, pins=profile.pins, size=f"{im.width}x{im.height}",
                        frames=im.frames_per_tap)
    floor = TrackSettings().min_pins_for(profile.pins)
    disp_all: list[np.ndarray] = []
    taxel_all: list[np.ndarray] = []
    detected: list[int] = []
    tracked: list[int] = []
    spent, frames_done = 0.0, 0
    with SimRig(STIMULUS, seed=RUN_SEED, sensor=profile) as rig:
        rest_gap = cKDTree(rig.rest_px).query(rig.rest_px, k=2)[0][:, 1]
        neutral = rig.neutral()
        try:
            extractor = TapExtractor(neutral.frames[0], track=TrackSettings(min_pins=1))
        except EdgetraceError as exc:
            score.errors.append(f"neutral: {exc}")
            return score, np.empty(0), np.empty(0)
        order = assign(extractor.neutral_pins, neutral.pins_px[0], 0.5 * float(rest_gap.min()))
        if not np.all(order >= 0) or len(set(order.tolist())) != extractor.pins:
            score.errors.append("neutral: the extractor's pins do not match the true pins one to one")
            return score, np.empty(0), np.empty(0)
        gap = rest_gap[order]
        for pose, depth in _poses(np.random.default_rng(seed % 2**32)):
            tap = rig.tap(pose, depth)
            score.taps += 1
            detected += [len(extractor.detector.detect(f)) for f in tap.frames]
            started = time.perf_counter()
            try:
                result = extractor.extract(tap.frames)
            except EdgetraceError as exc:
                score.errors.append(f"tap {score.taps - 1} (x {pose.x_mm:g} mm, depth {depth:g} mm): {exc}")
                continue
            finally:
                spent += time.perf_counter() - started
                frames_done += len(tap.frames)
            true = tap.pins_px[:, order]
            pos = result.positions
            seen = np.isfinite(pos[..., 0])
            found = seen.sum(axis=1)
            tracked += found.tolist()
            if found.min() < floor:
                score.too_few += 1
            off = np.linalg.norm(pos - true, axis=2)
            score.misassigned += int(np.count_nonzero(seen & (off > 0.5 * gap[None, :])))
            both = seen & seen[0][None, :]
            err = (pos - pos[0]) - (true - true[0])
            disp_all.append(np.linalg.norm(err, axis=2)[both])
            shaken = true if tap.shake_px is None else true - tap.shake_px[:, None, :]
            peak = (shaken - shaken[0])[result.peak_frame]
            taxel = result.taxels - np.r_[peak[:, 0], peak[:, 1]]
            taxel_all.append(np.hypot(taxel[:extractor.pins], taxel[extractor.pins:]))
    score.fewest_detected = min(detected) if detected else 0
    score.fewest_tracked = min(tracked) if tracked else 0
    score.ms_per_frame = 1000.0 * spent / max(frames_done, 1)
    disp = np.concatenate(disp_all) if disp_all else np.empty(0)
    taxels = np.concatenate(taxel_all) if taxel_all else np.empty(0)
    if disp.size:
        score.disp_median, score.disp_p95, score.disp_max = (float(v) for v in
                                                             np.percentile(disp, [50, 95, 100]))
    if taxels.size:
        score.taxel_p95, score.taxel_max = (float(v) for v in np.percentile(taxels, [95, 100]))
    return score, disp.astype(np.float32), taxels.astype(np.float32)


def _row(s: SensorScore) -> str:
    failed = s.too_few + len(s.errors)
    return (f"| {s.name} | {s.jitter_px:g} | {s.pins} | {s.size} | {s.frames} | {failed}/{s.taps} | "
            f"{s.fewest_detected}/{s.pins} | {s.fewest_tracked}/{s.pins} | {s.disp_median:.2f} | "
            f"{s.disp_p95:.2f} | {s.disp_max:.2f} | {s.taxel_p95:.2f} | {s.misassigned} | "
            f"{s.ms_per_frame:.1f} |")


HEADER = ("| sensor | jitter px | pins | image | frames | taps failed | fewest detected | fewest tracked | "
          "disp median | disp p95 | disp max | taxel p95 | mis-assigned | ms/frame |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def aggregate(scores: Sequence[SensorScore], pooled: Pooled) -> dict[str, Any]:
    """Totals over the sensors of one pin jitter."""
    disp = np.concatenate(pooled.disp) if pooled.disp else np.empty(0)
    taxel = np.concatenate(pooled.taxel) if pooled.taxel else np.empty(0)

    def pct(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) if a.size else float("nan")

    return {
        "sensors": len(scores),
        "taps": sum(s.taps for s in scores),
        "taps_failed": sum(s.too_few + len(s.errors) for s in scores),
        "sensors_failing": sum(1 for s in scores if s.too_few or s.errors),
        "too_few_pins_taps": sum(s.too_few for s in scores)
        + sum(1 for s in scores for e in s.errors if "TooFewPins" in e or "fewer than" in e),
        "misassigned_pin_frames": sum(s.misassigned for s in scores),
        "sensors_misassigning": sum(1 for s in scores if s.misassigned),
        "disp_median_px": pct(disp, 50), "disp_p95_px": pct(disp, 95), "disp_max_px": pct(disp, 100),
        "taxel_p95_px": pct(taxel, 95), "taxel_max_px": pct(taxel, 100),
        "ms_per_frame_median": float(np.median([s.ms_per_frame for s in scores])) if scores else 0.0,
    }


def report(scores: Sequence[SensorScore], pooled: dict[float, Pooled], worst: int) -> str:
    """The markdown tables: the worst sensors per jitter, then the aggregate per jitter."""
    lines: list[str] = []
    for jitter in sorted(pooled):
        group = [s for s in scores if s.jitter_px == jitter]
        lines += ["", f"Worst {min(worst, len(group))} of {len(group)} sensors at {jitter:g} px pin jitter:",
                  "", HEADER]
        lines += [_row(s) for s in sorted(group, key=SensorScore.badness)[:worst]]
        for s in sorted(group, key=SensorScore.badness)[:worst]:
            lines += [f"  {s.name} j{s.jitter_px:g}: {e}" for e in s.errors[:2]]
    lines += ["", "| jitter px | sensors | taps | taps failed | sensors failing | mis-assigned pin-frames "
              "| sensors mis-assigning | disp median | disp p95 | disp max | taxel p95 | taxel max "
              "| ms/frame |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for jitter in sorted(pooled):
        a = aggregate([s for s in scores if s.jitter_px == jitter], pooled[jitter])
        lines.append(f"| {jitter:g} | {a['sensors']} | {a['taps']} | {a['taps_failed']} | "
                     f"{a['sensors_failing']} | {a['misassigned_pin_frames']} | "
                     f"{a['sensors_misassigning']} | "
                     f"{a['disp_median_px']:.3f} | {a['disp_p95_px']:.3f} | {a['disp_max_px']:.2f} | "
                     f"{a['taxel_p95_px']:.3f} | {a['taxel_max_px']:.2f} | {a['ms_per_frame_median']:.1f} |")
    return "\n".join(lines)


def _seeds(spec: str) -> list[int]:
    """``A:B`` (a range) or a comma-separated list of seeds."""
    if ":" in spec:
        lo, hi = (int(v) for v in spec.split(":", 1))
        return list(range(lo, hi))
    return [int(v) for v in spec.split(",") if v.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    from edgetrace.experiments.pool import run_all

    p = argparse.ArgumentParser(prog="python -m edgetrace.experiments.pins_family",
                                description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0:200", help="sensor seeds, A:B or a list (default 0:200)")
    p.add_argument("--extra", default="", help="more sensor seeds, comma-separated")
    p.add_argument("--robustness", type=int, default=0, metavar="N",
                   help="also the sensors of the robustness benchmark's first N draws at each jitter")
    p.add_argument("--jitter", type=float, nargs="+", default=[1.0, 2.0], help="pin jitter px (default 1 2)")
    p.add_argument("--worst", type=int, default=12, help="rows in each worst-sensors table")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (spawned)")
    p.add_argument("--json", type=Path, default=None, help="also write every sensor's figures here")
    args = p.parse_args(argv)
    work: list[tuple[int, float]] = []
    for jitter in args.jitter:
        seeds = _seeds(args.seeds) + (_seeds(args.extra) if args.extra else [])
        if args.robustness:
            from edgetrace.experiments.robustness import draws

            seeds += [d.sensor_seed for d in draws(args.robustness, jitter)]
        work += [(seed, jitter) for seed in dict.fromkeys(seeds)]
    pooled: dict[float, Pooled] = {j: Pooled() for j in args.jitter}
    scores: list[SensorScore] = []

    def done(out: tuple[SensorScore, np.ndarray, np.ndarray]) -> None:
        score, disp, taxel = out
        scores.append(score)
        pooled[score.jitter_px].disp.append(disp)
        pooled[score.jitter_px].taxel.append(taxel)
        print(_row(score), file=sys.stderr, flush=True)

    run_all(score_sensor, work, args.jobs, done)
    print(report(scores, pooled, args.worst))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps([dataclasses.asdict(s) for s in scores], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
