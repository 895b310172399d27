"""A recording replayed offline: each tap's taxels re-extracted from its recorded frames by the real pin
extractor (services/pins/extract.py), and the model re-run on them in the run's own order — the
reference tap and σn calibrated as the run did it, every line offered to the model offered again, every
prediction made again — so a recording from the real rig is a dataset, and the extraction and model can
be checked."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from edgetrace.services.coordinator import core
from edgetrace.services.coordinator.presets import Policy, preset
from edgetrace.services.coordinator.trace import Calibration
from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.observe.recording import Recording
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import DetectorSettings, TrackSettings
from edgetrace.shared.errors import ConfigError, EdgetraceError

log = logging.getLogger(__name__)


@dataclass
class Replay:
    """What the replay found; differences are replayed minus recorded."""

    taps: int = 0
    reextracted: int = 0
    failed: dict[int, str] = field(default_factory=dict)
    taxel_diff_px: list[float] = field(default_factory=list)
    """Largest |Δ taxel| of each re-extracted tap."""
    lines_offered: int = 0
    lines_added: int = 0
    lines_added_recorded: int = 0
    edge_diff_mm: list[float] = field(default_factory=list)
    r_diff_mm: list[float] = field(default_factory=list)
    phi_diff: list[float] = field(default_factory=list)

    def summary(self) -> str:
        """A few lines for people."""
        def stats(values: list[float], unit: str) -> str:
            if not values:
                return "none"
            a = np.abs(np.asarray(values))
            return f"mean {a.mean():.3f}{unit}, max {a.max():.3f}{unit} over {len(a)}"

        rows = [
            f"taps: {self.taps}, re-extracted from their frames: {self.reextracted}, "
            f"failed: {len(self.failed)}"
            + "".join(f"\n  tap {i}: {why}" for i, why in sorted(self.failed.items())[:5]),
            f"|taxels re-extracted − recorded| per tap (largest pin): {stats(self.taxel_diff_px, ' px')}",
            f"lines offered: {self.lines_offered}, added: {self.lines_added} (recorded: "
            f"{self.lines_added_recorded})",
            f"|edge on a line, replayed − recorded|: {stats(self.edge_diff_mm, ' mm')}",
            f"|prediction r, replayed − recorded|: {stats(self.r_diff_mm, ' mm')}",
            f"|prediction φ, replayed − recorded|: {stats(self.phi_diff, '')}",
        ]
        return "\n".join(rows)


def reextract(rec: Recording, *, detect: DetectorSettings | None = None,
              track: TrackSettings | None = None, result: Replay | None = None) -> dict[int, np.ndarray]:
    """Tap index → taxels re-extracted from the tap's recorded frames, against the first recorded frame
    (out of contact, as the pins service's neutral is); taps without frames, or whose extraction fails
    (recorded in ``result.failed``), are left out."""
    result = result if result is not None else Replay()
    with_frames = [t for t in rec.taps if rec.frames.get(t.tap_id)]
    if not with_frames:
        return {}
    extractor = TapExtractor(rec.frames[with_frames[0].tap_id][0], detect=detect, track=track)
    out: dict[int, np.ndarray] = {}
    for t in with_frames:
        try:
            out[t.index] = extractor.extract(rec.frames[t.tap_id], label=f"tap {t.tap_id}").taxels
        except EdgetraceError as exc:
            result.failed[t.index] = str(exc)
    return out


def replay(rec: Recording, *, settings: ModelSettings | None = None) -> Replay:
    """Re-extract and re-run ``rec`` (see the module's docstring)."""
    if not rec.taps:
        raise ConfigError(f"{rec.path} holds no taps to replay")
    result = Replay(taps=len(rec.taps), lines_added_recorded=sum(ln.added for ln in rec.lines))
    fresh = reextract(rec, result=result)
    result.reextracted = len(fresh)
    taxels = {}
    for t in rec.taps:
        recorded = t.taxels.numpy().astype(float)
        if t.index in fresh:
            result.taxel_diff_px.append(float(np.abs(fresh[t.index] - recorded).max()))
        taxels[t.index] = fresh.get(t.index, recorded)
    model = OnlineModel(settings, name="replay")
    cal = _calibration(rec, taxels)
    model.set_reference(cal.reference, sigma_n=cal.sigma_n_px)
    for kind, at in rec.order:
        if kind == "line" and rec.lines[at].revision >= 0:
            _offer(model, rec, at, taxels, result)
        elif kind == "prediction" and at in rec.predictions:
            _predict(model, rec, at, taxels, result)
    return result


def _calibration(rec: Recording, taxels: dict[int, np.ndarray]) -> Calibration:
    """The reference tap and σn as the run took them: its policy's calibration of its reference taps."""
    policy = Policy.from_dict(rec.settings) if rec.settings else preset("paper")
    refs = [t.index for t in rec.taps if t.phase == "reference"] or [rec.taps[0].index]
    return core.calibrate(policy, [taxels[i] for i in refs])


def _offer(model: OnlineModel, rec: Recording, at: int, taxels: dict[int, np.ndarray],
           result: Replay) -> None:
    line = rec.lines[at]
    result.lines_offered += 1
    given = line.edge_mm if line.labels == "energy" else None  # the coordinator placed its edge
    res = model.add_line(np.stack([taxels[i] for i in line.taps]), np.asarray(line.positions_mm), given)
    result.lines_added += int(res.added)
    result.edge_diff_mm.append(float(res.edge_mm) - line.edge_mm)


def _predict(model: OnlineModel, rec: Recording, index: int, taxels: dict[int, np.ndarray],
             result: Replay) -> None:
    recorded = rec.predictions[index]
    try:
        pred = model.predict(taxels[index])
    except EdgetraceError as exc:
        log.info("tap %d: no prediction: %s", index, exc)
        return
    if recorded.r_mm is not None and math.isfinite(pred.r_mm):
        result.r_diff_mm.append(pred.r_mm - recorded.r_mm)
    if recorded.phi is not None and math.isfinite(pred.phi):
        result.phi_diff.append(pred.phi - recorded.phi)
