"""The contour-following policy of the paper: Algorithm 1 (Bootstrap, then Exploration and Localisation
until back within one step of the start), 2 (Exploration), 3 (Localisation) and 4 (Bootstrap).

Conventions: the trace goes anticlockwise, so the object is on the left of the exploration direction and
every localisation line points outward (its right normal). ``r`` is the position along that line minus the
edge's, so r > 0 is over free space and the corrective move is −r. The model's labels keep that sign
because every line it is given is oriented the same way. Which side of the bootstrap line is the object is
read off the taps themselves: the pins move more where the sensor presses on the object than over free space.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from services.coordinator import geometry as geo
from services.coordinator.record import EdgeRecord, LineRecord, RunRecord, TapRecord, finite_or_none
from services.coordinator.rig import Model, Prediction, Rig, TapSample
from services.coordinator.settings import PolicySettings
from services.model.dissimilarity import locate_edge
from shared.errors import Conflict, EdgetraceError, RemoteError
from shared.rig_messages import Pose

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Progress:
    """What a progress display needs after each step."""

    step: int
    taps: int
    lines_added: int
    edge: tuple[float, float] | None
    phase: str
    done: bool = False
    reason: str = ""


class RunStopped(Exception):
    """Raised inside the policy to end a run with a recorded reason."""

    def __init__(self, reason: str, *, completed: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.completed = completed


@dataclass(frozen=True)
class _Frame:
    """Where a localisation happens: a point on the exploration line, the outward normal, the sensor angle."""

    point: np.ndarray
    normal: np.ndarray
    theta: float


class ContourFollower:
    """Runs the policy once on a rig with a model and fills a RunRecord as it goes."""

    def __init__(self, rig: Rig, model: Model, settings: PolicySettings | None = None, *,
                 start: Pose | None = None, record: RunRecord | None = None,
                 on_progress: Callable[[Progress], None] | None = None) -> None:
        self.rig = rig
        self.model = model
        self.s = settings or PolicySettings()
        self.start = start or Pose(x_mm=0.0, y_mm=0.0, theta_rad=self.s.start_theta_rad)
        self.record = record or RunRecord(settings=self.s.as_dict())
        self.record.settings = self.s.as_dict()
        self.record.start = (self.start.x_mm, self.start.y_mm, self.start.theta_rad)
        self.on_progress = on_progress
        self._origin = np.array([self.start.x_mm, self.start.y_mm])
        self._tangent0 = np.array([0.0, 1.0])
        self._theta = self.start.theta_rad
        self._edges: list[np.ndarray] = []
        self._direction = self._tangent0
        self._contact_mid = 0.0
        self._free_level = 0.0

    # Algorithm 1 ---------------------------------------------------------------------------------------
    def run(self) -> RunRecord:
        """Trace the contour; always returns the record, with ``completed`` and ``reason`` set."""
        rec = self.record
        rec.started_s = time.time()
        try:
            self._bootstrap()
            while True:
                if geo.loop_closed(self._edges, self._origin, self.s.step_mm, self.s.leave_start_steps):
                    raise RunStopped(f"back within one step of the start after {rec.steps} steps",
                                     completed=True)
                if rec.steps >= self.s.max_steps:
                    raise RunStopped(f"step limit reached: {rec.steps} steps without returning to the start")
                rec.steps += 1
                self._step(rec.steps)
        except RunStopped as stop:
            rec.completed, rec.reason = stop.completed, stop.reason
        except RemoteError as exc:
            rec.completed, rec.reason = False, f"the rig or model refused a request: {exc}"
        except EdgetraceError as exc:
            rec.completed, rec.reason = False, f"{type(exc).__name__}: {exc}"
        rec.ended_s = time.time()
        rec.timings_s["run"] = rec.wall_s
        log.info("run ended: %s", rec.reason)
        self._report("done", done=True)
        return rec

    # Algorithm 4 ---------------------------------------------------------------------------------------
    def _bootstrap(self) -> None:
        """Reference tap, triangle, steepest descent of dissimilarity, a labelled line, one step along."""
        ref = self._tap(self.start, "reference", 0)
        self.model.set_reference(ref.taxels)
        corners = geo.triangle(self._origin + self.s.triangle_offset_mm, self.s.triangle_leg_mm)
        taps = [self._tap(self._pose(p, self._theta), "triangle", 0) for p in corners]
        dissim = [float(np.linalg.norm(t.taxels - ref.taxels)) for t in taps]
        descent = geo.steepest_descent(corners, dissim)
        offsets = geo.line_positions(self.s.taps_per_line, self.s.line_half_width_mm)
        line_taps = [self._tap(self._pose(self._origin + s * descent, self._theta), "bootstrap_line", 0)
                     for s in offsets]
        inner, outer = _end_contact(line_taps)
        # a fraction of the way from free space to pressing on the object: above the noise floor
        self._free_level = min(inner, outer)
        self._contact_mid = self._free_level + self.s.contact_fraction * abs(inner - outer)
        normal = descent if outer < inner else -descent
        if normal is not descent:
            line_taps.reverse()
        frame = _Frame(self._origin, normal, self._theta)
        edge, _ = self._collect_line(frame, 0, "bootstrap_line", line_taps)
        self._add_edge(edge, 0, "line")
        self._tangent0 = self._direction = geo.left_normal(normal)
        self._report("bootstrap")
        self._localise(_Frame(edge + self.s.step_mm * self._tangent0, normal, self._theta), 0, final=True)
        if self.s.realign_start:
            self._tangent0 = geo.unit(self._edges[-1] - self._edges[-2])

    def _step(self, step: int) -> None:
        """One Exploration and Localisation; a line with no contact is retried turned toward the object."""
        frame = self._explore()
        for attempt in range(self.s.recover_turns + 1):
            if self._localise(frame, step, final=attempt == self.s.recover_turns):
                return
            log.info("step %d: no contact along the line; turning %d° toward the object", step,
                     round((attempt + 1) * self.s.recover_turn_deg))
            frame = self._turned(math.radians((attempt + 1) * self.s.recover_turn_deg))

    def _turned(self, turn_rad: float) -> _Frame:
        """Half a step from the last edge point, along the exploration direction turned left ``turn_rad``."""
        direction = geo.rotate(self._direction, turn_rad)
        return self._frame_along(self._edges[-1] + 0.5 * self.s.step_mm * direction, direction)

    # Algorithm 2 ---------------------------------------------------------------------------------------
    def _explore(self) -> _Frame:
        """Extrapolate through the last two edge points; turn the sensor with it; one step along."""
        if self.s.arc_turn_max_deg > 0 and len(self._edges) >= 3:
            point, direction = geo.extrapolate_arc(self._edges, self.s.step_mm,
                                                   math.radians(self.s.arc_turn_max_deg))
        else:
            point, direction = geo.extrapolate(self._edges[-2], self._edges[-1], self.s.step_mm)
        self._direction = direction
        return self._frame_along(point, direction)

    def _frame_along(self, point: np.ndarray, direction: np.ndarray) -> _Frame:
        if self.s.turn_sensor:
            turn = geo.heading(direction) - geo.heading(self._tangent0)
            self._theta = geo.unwrap_to(self.start.theta_rad + turn, self._theta)
        return _Frame(point, geo.right_normal(direction), self._theta)

    # Algorithm 3 ---------------------------------------------------------------------------------------
    def _localise(self, frame: _Frame, step: int, *, final: bool) -> bool:
        """Tap, move by the predicted r, tap again; if the model contradicts itself, collect a line.
        Returns False (and adds no edge point) if that line found no contact and this is not ``final``."""
        tap = self._tap(self._pose(frame.point, frame.theta), "localise", step)
        pred = self._predict(tap)
        for _ in range(self.s.corrections):
            move = float(np.clip(pred.r_mm, -self.s.max_move_mm, self.s.max_move_mm))
            tap = self._tap(self._pose(_xy(tap.reached) - move * frame.normal, frame.theta), "localise", step)
            pred = self._predict(tap)
            if abs(pred.r_mm) <= self._tolerance(pred):
                break
        located = abs(pred.r_mm) <= self._tolerance(pred)
        if not located and not final and self.s.recover_turns and self._grazing(tap):
            log.info("step %d: the model failed on a tap that only grazes the object (overshot a corner)",
                     step)
            return False
        if located and not (self.s.contact_checks and self._off(tap)):
            at = _xy(tap.reached)
            edge = at - pred.r_mm * frame.normal if self.s.refine_edge else at
            self._add_edge(edge, step, "prediction")
        else:
            edge, contact = self._collect_line(frame, step, "line")
            if contact == "none" and not final and self.s.recover_turns:
                return False
            self._add_edge(edge, step, "line")
        self._report("localise")
        return True

    def _tolerance(self, pred: Prediction) -> float:
        return max(self.s.tolerance_mm, self.s.tolerance_sd * pred.r_sd_mm)

    def _collect_line(self, frame: _Frame, step: int, phase: str,
                      taken: list[TapSample] | None = None) -> tuple[np.ndarray, str]:
        """Taps over ±half width along the outward normal, labelled and added; returns the edge point and
        the line's contact ("none", "all", "edge"). An unbracketed minimum is retaken, if the settings
        allow, centred on the end it fell at — or inward if no tap touched, outward if every tap pressed."""
        centre = 0.0
        for attempt in range(self.s.retake_unbracketed + 1):
            result, line = self._line(frame, step, phase, centre, taken if attempt == 0 else None)
            edge = frame.point + result * frame.normal
            if line.bracketed or attempt == self.s.retake_unbracketed:
                return edge, line.contact
            if self.s.contact_checks and line.contact == "none" and self.s.recover_turns:
                return edge, line.contact  # overshot a turn: turning toward the object finds it
            way = {"none": -1.0, "all": 1.0}.get(line.contact, result - centre)
            centre += math.copysign(self.s.line_half_width_mm, way)
            log.info("step %d: line minimum at its end (%.1f mm, contact %s); retaking centred at %.1f mm",
                     step, result, line.contact, centre)
        raise AssertionError("unreachable")

    def _line(self, frame: _Frame, step: int, phase: str, centre: float,
              taken: list[TapSample] | None) -> tuple[float, LineRecord]:
        offered = sum(1 for line in self.record.lines if line.revision >= 0)
        if offered >= self.s.max_lines:
            raise RunStopped(f"line limit reached: {offered} lines offered to the model by step {step} "
                             "(the model keeps failing: the edge is lost)")
        offsets = geo.line_positions(self.s.taps_per_line, self.s.line_half_width_mm, centre)
        taps = taken or [self._tap(self._pose(frame.point + s * frame.normal, frame.theta), phase, step)
                         for s in offsets]
        positions = _positions(taps, frame)
        taxels = np.stack([t.taxels for t in taps])
        contact = self._contact(taps)
        if self.s.contact_checks and contact != "edge":
            return self._unlabelled(frame, step, phase, taps, positions, contact)
        if self.s.skip_explained and self.record.lines_added > 0:
            explained = self._explained(taxels, positions)
            if explained is not None:
                log.info("step %d: the model already explains the line (edge at %.1f mm); not added", step,
                         explained)
                return explained, self._kept_line(step, phase, taps, frame, positions, explained,
                                                  bracketed=True, contact=contact)
        try:
            with self._timed("add_line"):
                res = self.model.add_line(taxels, positions)
            edge_mm, phi, bracketed = float(res.edge_mm), float(res.phi), bool(res.bracketed)
            added, revision = bool(res.added), int(res.revision)
        except (Conflict, RemoteError) as exc:
            if isinstance(exc, RemoteError) and exc.code != Conflict.code:
                raise
            log.warning("step %d: the model refused the line: %s", step, exc)
            edge_mm, phi, bracketed, added, revision = float(positions[np.argmin(
                np.linalg.norm(taxels - self._reference_taxels(), axis=1))]), math.nan, False, False, -1
        line = LineRecord(step=step, phase=phase, taps=[self._index_of(t) for t in taps],
                          centre=(float(frame.point[0]), float(frame.point[1])),
                          direction=(float(frame.normal[0]), float(frame.normal[1])),
                          positions_mm=positions.tolist(), edge_mm=edge_mm, phi=finite_or_none(phi) or 0.0,
                          bracketed=bracketed, added=added, revision=revision,
                          contact=contact)
        self.record.lines.append(line)
        return edge_mm, line

    def _explained(self, taxels: np.ndarray, positions: np.ndarray) -> float | None:
        """The line's edge if the model already predicts the labels of its taps near the edge within the
        tolerance (so adding it would teach nothing), else None."""
        edge = locate_edge(taxels, positions, self._reference_taxels())
        if not edge.bracketed:
            return None
        labels = positions - edge.edge_mm
        near = np.abs(labels) <= 0.5 * self.s.line_half_width_mm
        with self._timed("predict"):
            for tap, label in zip(taxels[near], labels[near], strict=True):
                pred = self.model.predict(tap)
                if not abs(pred.r_mm - label) <= self.s.tolerance_mm:
                    return None
        return float(edge.edge_mm)

    # plumbing ------------------------------------------------------------------------------------------
    def _tap(self, pose: Pose, phase: str, step: int) -> TapSample:
        if len(self.record.taps) >= self.s.max_taps:
            raise RunStopped(f"tap limit reached: {len(self.record.taps)} taps")
        with self._timed("taps"):
            sample = self.rig.tap(pose, self.s.tap_depth_mm)
        self.record.taps.append(TapRecord(
            index=len(self.record.taps), tap_id=sample.tap_id, phase=phase, step=step,
            commanded=(pose.x_mm, pose.y_mm, pose.theta_rad),
            reached=(sample.reached.x_mm, sample.reached.y_mm, sample.reached.theta_rad),
            taxels=sample.taxels, pins_found=sample.pins_found, started_s=sample.started_s,
            ended_s=sample.ended_s))
        return sample

    def _predict(self, sample: TapSample) -> Prediction:
        with self._timed("predict"):
            pred = self.model.predict(sample.taxels)
        tap = self.record.taps[-1]
        tap.r_mm, tap.phi = finite_or_none(pred.r_mm), finite_or_none(pred.phi)
        tap.r_sd_mm, tap.revision = finite_or_none(pred.r_sd_mm), int(pred.revision)
        if not math.isfinite(pred.r_mm):
            raise RunStopped(f"the model predicted a non-finite r at tap {tap.index}")
        return pred

    def _unlabelled(self, frame: _Frame, step: int, phase: str, taps: list[TapSample],
                    positions: np.ndarray, contact: str) -> tuple[float, LineRecord]:
        """A line that did not cross the edge (it touched nothing, or pressed on the object all along):
        kept in the record, not given to the model; its "edge" is its end nearest the edge."""
        log.info("step %d: the line did not cross the edge (contact %s); not given to the model", step,
                 contact)
        end = float(positions[0] if contact == "none" else positions[-1])
        return end, self._kept_line(step, phase, taps, frame, positions, end,
                                    bracketed=False, contact=contact)

    def _kept_line(self, step: int, phase: str, taps: list[TapSample], frame: _Frame, positions: np.ndarray,
                   edge_mm: float, *, bracketed: bool, contact: str) -> LineRecord:
        """Record a line that is kept in the run record but not given to the model."""
        line = LineRecord(step=step, phase=phase, taps=[self._index_of(t) for t in taps],
                          centre=(float(frame.point[0]), float(frame.point[1])),
                          direction=(float(frame.normal[0]), float(frame.normal[1])),
                          positions_mm=positions.tolist(), edge_mm=edge_mm, phi=0.0,
                          bracketed=bracketed, added=False, revision=-1, contact=contact)
        self.record.lines.append(line)
        return line

    def _off(self, tap: TapSample) -> bool:
        """The tap touched nothing (pins moved no more than over free space)."""
        return float(np.linalg.norm(tap.taxels)) <= self._contact_mid

    def _grazing(self, tap: TapSample) -> bool:
        """The tap barely touches: its pin movement is well below the reference tap's, taken on the edge."""
        if not (self.s.contact_checks and self.s.grazing_fraction > 0):
            return False
        on_edge = float(np.linalg.norm(self._reference_taxels()))
        level = self._free_level + self.s.grazing_fraction * (on_edge - self._free_level)
        return float(np.linalg.norm(tap.taxels)) < level

    def _contact(self, taps: list[TapSample]) -> str:
        """Whether a line touched the object: pins move far more pressing on it than over free space."""
        touching = [float(np.linalg.norm(t.taxels)) > self._contact_mid for t in taps]
        return "all" if all(touching) else "edge" if any(touching) else "none"

    @contextlib.contextmanager
    def _timed(self, what: str) -> Iterator[None]:
        """Add the time spent in the block to the record's ``timings_s[what]``."""
        started = time.perf_counter()
        try:
            yield
        finally:
            spent = time.perf_counter() - started
            self.record.timings_s[what] = self.record.timings_s.get(what, 0.0) + spent

    def _reference_taxels(self) -> np.ndarray:
        return self.record.taps[0].taxels

    def _index_of(self, sample: TapSample) -> int:
        for tap in reversed(self.record.taps):
            if tap.tap_id == sample.tap_id:
                return tap.index
        raise KeyError(sample.tap_id)

    def _add_edge(self, point: np.ndarray, step: int, source: str) -> None:
        self._edges.append(np.asarray(point, dtype=float))
        self.record.edges.append(EdgeRecord(step=step, x_mm=float(point[0]), y_mm=float(point[1]),
                                            source=source))

    def _pose(self, point: np.ndarray, theta: float) -> Pose:
        return Pose(x_mm=float(point[0]), y_mm=float(point[1]), theta_rad=float(theta))

    def _report(self, phase: str, *, done: bool = False) -> None:
        if self.on_progress is None:
            return
        edge = (float(self._edges[-1][0]), float(self._edges[-1][1])) if self._edges else None
        self.on_progress(Progress(step=self.record.steps, taps=len(self.record.taps),
                                  lines_added=self.record.lines_added, edge=edge, phase=phase, done=done,
                                  reason=self.record.reason if done else ""))


def _xy(pose: Pose) -> np.ndarray:
    return np.array([pose.x_mm, pose.y_mm], dtype=float)


def _positions(taps: list[TapSample], frame: _Frame) -> np.ndarray:
    """Where each tap of a line was along it: the reached poses projected on the line, or the commanded
    ones if robot noise made the reached ones out of order."""
    reached = np.array([float(np.dot(_xy(t.reached) - frame.point, frame.normal)) for t in taps])
    if np.all(np.diff(reached) > 0):
        return reached
    return np.array([float(np.dot(_xy(t.commanded) - frame.point, frame.normal)) for t in taps])


def _end_contact(taps: list[TapSample]) -> tuple[float, float]:
    """Mean pin movement (‖taxels‖) over the first and the last quarter of a line's taps."""
    k = max(1, len(taps) // 4)
    first, last = (float(np.mean([np.linalg.norm(t.taxels) for t in end])) for end in (taps[:k], taps[-k:]))
    return first, last
