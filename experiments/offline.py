"""The paper's offline test (Table I): a model built from 1, 3 or 5 lines of taps taken at different sensor
angles to the edge, tested on a grid of taps over r −10…10 mm and angles −45…45°.

Runs in process (SimRig + TapExtractor + OnlineModel), after a reference tap on the edge at angle 0. The
training lines are labelled one of two ways (``OfflineSettings.labels``):

- ``known`` (default, the paper's offline setup): the robot took the taps at known offsets from the edge, so
  each tap's r is its reached offset along the edge normal; φ is still latent, found per line by the model.
  This tests the GP-LVM's inference alone.
- ``dissimilarity``: each line is labelled as online, r from the dissimilarity minimum (which lines taken at
  an angle shift, biasing r); this is what the online runs test.

φ is a latent with an arbitrary
sign, offset and scale, so it is compared with the angle mapped to −2…2 (−45° → −2, 45° → 2) after the
least-squares affine map a·φ + b from predicted φ to that mapped angle over the test taps that are not r
anomalies: the most favourable reading of φ as an angle, fixed once per model. Anomalies as in the paper:
|r̂| > 12 mm, |mapped φ| > 3; each error is the mean and SD of |error| over the taps that are not anomalies.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from edgetrace.experiments.local import LocalRig
from edgetrace.services.coordinator import geometry as geo
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.rig_messages import Pose

# Training angles: one line at the reference angle (0°); more lines spread evenly over the test range
# −45…45° with its ends included, so no test angle is extrapolated in φ. The order (0° first, then
# outward) does not change the result: the refit of θ and every φ reaches the same optimum in any order.
TRAIN_ANGLES_DEG: dict[int, tuple[float, ...]] = {
    1: (0.0,),
    3: (0.0, -45.0, 45.0),
    5: (0.0, -22.5, 22.5, -45.0, 45.0),
}


class Labels(StrEnum):
    """How Table I's training lines are labelled: by their known offsets, or by dissimilarity."""

    KNOWN = "known"
    DISSIMILARITY = "dissimilarity"


R_ANOMALY_MM = 12.0
PHI_ANOMALY = 3.0
ANGLE_SPAN_DEG = 45.0
PHI_SPAN = 2.0


@dataclass(frozen=True)
class OfflineSettings:
    stimulus: str = "circle"
    seed: int = 0
    taps_per_line: int = 21
    half_width_mm: float = 10.0
    test_offsets_mm: tuple[float, ...] = tuple(float(v) for v in np.arange(-10.0, 10.5, 1.0))
    test_angles_deg: tuple[float, ...] = (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0)
    line_counts: tuple[int, ...] = (1, 3, 5)
    labels: str = "known"

    def __post_init__(self) -> None:
        if self.labels not in set(Labels):
            raise ConfigError(f"labels must be one of {', '.join(Labels)}, not {self.labels!r}",
                              field="labels")


@dataclass
class OfflineRow:
    lines: int
    train_taps: int
    test_taps: int
    r_error_mean_mm: float
    r_error_sd_mm: float
    phi_error_mean: float
    phi_error_sd: float
    anomalies_r: int
    anomalies_phi: int
    phi_map: tuple[float, float] = (1.0, 0.0)
    lines_added: int = 0
    labels: str = "known"
    train_angles_deg: tuple[float, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TestSet:
    __test__ = False  # not a pytest class

    """Taps on a grid of (r, angle) and their taxels, shared by every model size."""

    r_mm: np.ndarray
    angle_deg: np.ndarray
    taxels: np.ndarray = field(repr=False)


class EdgeFrame:
    """The start of a stimulus: where the edge is, which way is out, to place taps at (r, angle)."""

    def __init__(self, outline_mm: np.ndarray) -> None:
        tangent = geo.unit(outline_mm[1] - outline_mm[-1])
        self.origin = np.asarray(outline_mm[0], dtype=float)
        self.normal = geo.right_normal(tangent)

    def pose(self, r_mm: float, angle_deg: float) -> Pose:
        p = self.origin + r_mm * self.normal
        return Pose(x_mm=float(p[0]), y_mm=float(p[1]), theta_rad=math.radians(angle_deg))


def evaluate(settings: OfflineSettings, *, model_factory: Any = None,
             progress: Any = None) -> list[OfflineRow]:
    """Table I on the simulated rig: one row per number of training lines."""
    from edgetrace.sim.rig import SimRig
    from edgetrace.sim.stimuli import load

    stimulus = load(settings.stimulus)
    rig = LocalRig(SimRig(stimulus, seed=settings.seed))
    frame = EdgeFrame(np.asarray(stimulus.outline_mm, dtype=float))
    reference = rig.tap(frame.pose(0.0, 0.0)).taxels
    angles = sorted({a for count in settings.line_counts for a in TRAIN_ANGLES_DEG[count]})
    lines = {a: _train_line(rig, frame, a, settings) for a in angles}
    tests = _test_set(rig, frame, settings, progress)
    rows = []
    for count in settings.line_counts:
        model = (model_factory or _online_model)()
        model.set_reference(reference)
        added = sum(_add(model, *lines[a], settings.labels) for a in TRAIN_ANGLES_DEG[count])
        preds = model.predict_batch(tests.taxels)
        row = score_predictions(count, tests, preds, 1 + count * settings.taps_per_line, added)
        row.labels, row.train_angles_deg = settings.labels, TRAIN_ANGLES_DEG[count]
        rows.append(row)
    return rows


def score_predictions(count: int, tests: TestSet, preds: list[Any], train_taps: int,
                      added: int) -> OfflineRow:
    """The paper's errors and anomaly counts for one model's predictions of the test set."""
    r_hat = np.array([p.r_mm for p in preds], dtype=float)
    phi_hat = np.array([p.phi for p in preds], dtype=float)
    target = tests.angle_deg / ANGLE_SPAN_DEG * PHI_SPAN
    ok_r = np.abs(r_hat) <= R_ANOMALY_MM
    a, b = fit_phi_map(phi_hat[ok_r], target[ok_r])
    phi_mapped = a * phi_hat + b
    ok_phi = np.abs(phi_mapped) <= PHI_ANOMALY
    r_err = np.abs(r_hat - tests.r_mm)[ok_r]
    phi_err = np.abs(phi_mapped - target)[ok_phi]
    return OfflineRow(lines=count, train_taps=train_taps, test_taps=len(preds),
                      r_error_mean_mm=_mean(r_err), r_error_sd_mm=_sd(r_err), phi_error_mean=_mean(phi_err),
                      phi_error_sd=_sd(phi_err), anomalies_r=int((~ok_r).sum()),
                      anomalies_phi=int((~ok_phi).sum()), phi_map=(a, b), lines_added=added)


def fit_phi_map(phi_hat: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Least-squares a, b with a·φ̂ + b ≈ target (resolves φ's sign, scale and offset); a = 0 if φ̂ is flat."""
    if len(phi_hat) < 2 or float(np.ptp(phi_hat)) < 1e-9:
        return 0.0, float(np.mean(target)) if len(target) else 0.0
    design = np.column_stack([phi_hat, np.ones_like(phi_hat)])
    (a, b), *_ = np.linalg.lstsq(design, target, rcond=None)
    return float(a), float(b)


def _train_line(rig: LocalRig, frame: EdgeFrame, angle_deg: float,
                settings: OfflineSettings) -> tuple[np.ndarray, np.ndarray]:
    offsets = geo.line_positions(settings.taps_per_line, settings.half_width_mm)
    taps = [rig.tap(frame.pose(float(s), angle_deg)) for s in offsets]
    positions = np.array([float(np.dot([t.reached.x_mm - frame.origin[0], t.reached.y_mm - frame.origin[1]],
                                       frame.normal)) for t in taps])
    if not np.all(np.diff(positions) > 0):
        positions = offsets
    return np.stack([t.taxels for t in taps]), positions


def _test_set(rig: LocalRig, frame: EdgeFrame, settings: OfflineSettings, progress: Any) -> TestSet:
    grid = [(r, a) for a in settings.test_angles_deg for r in settings.test_offsets_mm]
    taxels = []
    for r, a in grid:
        taxels.append(rig.tap(frame.pose(r, a)).taxels)
        if progress is not None:
            progress()
    return TestSet(np.array([g[0] for g in grid]), np.array([g[1] for g in grid]), np.stack(taxels))


def _add(model: Any, taxels: np.ndarray, r_mm: np.ndarray, labels: str) -> bool:
    """Give the model one training line, labelled as ``labels`` says; whether it was added."""
    if labels == Labels.KNOWN:
        return bool(model.add_labelled_line(taxels, r_mm).added)
    return bool(model.add_line(taxels, r_mm).added)


def _online_model() -> Any:
    from edgetrace.services.model.online import OnlineModel

    return OnlineModel()


def _mean(v: np.ndarray) -> float:
    return float(v.mean()) if len(v) else math.nan


def _sd(v: np.ndarray) -> float:
    return float(v.std()) if len(v) else math.nan
