"""The thin driver: carries out the decision core's actions against a Rig and a Model, fills the run
record through the Recorder, and reports progress. Every decision is the core's (``core.py``)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from edgetrace.services.coordinator import core
from edgetrace.services.coordinator import geometry as geo
from edgetrace.services.coordinator.actions import (
    AcceptEdge,
    AddLine,
    CollectLine,
    Correct,
    CrossLine,
    Deepen,
    Explained,
    Explore,
    KeepOut,
    LabelLine,
    LineOutcome,
    LineView,
    Recentre,
    Retake,
    StartAgain,
    Stop,
    Turn,
)
from edgetrace.services.coordinator.presets import Policy
from edgetrace.services.coordinator.record import RunRecord, TapRecord
from edgetrace.services.coordinator.recorder import Recorder
from edgetrace.services.coordinator.rig import Model, Rig, TapSample
from edgetrace.services.coordinator.trace import Contact, CornerLine, EdgeSource, Frame, Phase
from edgetrace.services.model.results import Prediction
from edgetrace.shared.errors import Conflict, EdgetraceError, RemoteError
from edgetrace.shared.rig_messages import Pose

log = logging.getLogger(__name__)
UNREADABLE = frozenset({"too_few_pins", "bad_frame"})
"""Error codes of a tap whose frames could not be read: worth taking again (``tap_retries``)."""


def _norms(taps: list[TapSample]) -> np.ndarray:
    return np.array([np.linalg.norm(t.taxels) for t in taps])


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
    """Carries the core's Stop out of the driver's loops."""

    def __init__(self, stop: Stop) -> None:
        super().__init__(stop.reason)
        self.stop = stop


class ContourFollower:
    """Runs a policy once on a rig with a model and fills a RunRecord as it goes."""

    def __init__(self, rig: Rig, model: Model, policy: Policy, *, start: Pose | None = None,
                 record: RunRecord | None = None,
                 on_progress: Callable[[Progress], None] | None = None) -> None:
        self.rig, self.model, self.policy = rig, model, policy
        self.state = core.begin(policy, start)
        self.record = record or RunRecord(settings={})
        self.record.settings = policy.as_dict()
        self.record.start = (self.state.start.x_mm, self.state.start.y_mm, self.state.start.theta_rad)
        self.rec = Recorder(self.record)
        self.on_progress = on_progress
        self._deepened = ""

    def run(self) -> RunRecord:
        """Trace the contour; always returns the record, with ``completed`` and ``reason`` set."""
        rec = self.record
        rec.started_s = time.time()
        try:
            self._bootstrap()
            while True:
                action = core.next_step(self.state, self.policy)
                if isinstance(action, Stop):
                    raise RunStopped(action)
                self._go(action)
                rec.steps = self.state.steps
                self._step(action.frame)
                self._after_step()
        except RunStopped as stopped:
            rec.completed, rec.reason = stopped.stop.completed, stopped.stop.reason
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
    def _bootstrap(self, refs: list[TapSample] | None = None) -> None:
        """Algorithm 4 from the reference taps (``refs`` if already taken at the start) to the first
        localisation; a rule may start it again elsewhere."""
        at = core.reference_pose(self.state)
        if refs is None:
            refs = [self._tap(at, Phase.REFERENCE, 0) for _ in range(core.reference_taps(self.policy))]
        cal = core.calibrate(self.policy, [t.taxels for t in refs])
        self.model.set_reference(cal.reference, sigma_n=cal.sigma_n_px)
        self.state = self.state.replace(model_taps=1)
        self.record.calibration = {"reference_taps": len(refs), "sigma_n_px": cal.sigma_n_px,
                                   **self._depth_said()}
        triangle = [self._tap(p, Phase.TRIANGLE, 0) for p in core.triangle(self.state, self.policy)]
        seen = [t.taxels for t in triangle]
        descent, poses = core.bootstrap_line(self.state, self.policy, cal.reference, seen)
        reference_norm = float(np.mean([np.linalg.norm(t.taxels) for t in refs]))
        line = self._bootstrap_line(descent, poses, reference_norm, cal.sigma_n_px)
        if isinstance(line, Deepen):
            self._deepen(line, judged=False)
            return
        taps, frame, reverse = line
        levels = self.state.levels
        assert levels is not None
        self.record.calibration.update(free_level_px=levels.free, pressing_level_px=levels.pressing,
                                       reference_level_px=levels.reference)
        if reverse:
            taps.reverse()
        edge = self._line(frame, 0, Phase.BOOTSTRAP_LINE, final=True, taken=taps)
        assert edge is not None, "a final line always gives an edge"
        self._accept(edge, 0)
        verdict = core.after_start_edge(self.state, self.policy, frame)
        if isinstance(verdict, StartAgain):
            log.info("%s", verdict.reason)
            self._start_again(verdict.reason, verdict.start)
            return
        if verdict is not None and self._recentre(verdict):
            return
        deeper = core.start_settled(self.state, self.policy, cal.sigma_n_px)
        if deeper is not None:
            self._deepen(deeper, judged=True)
            return
        unlearnt = core.start_learnt(self.state)
        if unlearnt is not None:
            raise RunStopped(unlearnt)
        self.state = core.keep_start_line(self.state, frame if verdict is None else None)
        self._report("bootstrap")
        self.state, first = core.first_localisation(self.state, self.policy, frame)
        self._localise(first, 0, final=True)
        self.state = core.after_bootstrap(self.state, self.policy)

    def _bootstrap_line(self, descent: np.ndarray, poses: list[Pose], reference_norm: float,
                        sigma_n_px: float | None) -> tuple[list[TapSample], Frame, bool] | Deepen:
        """The bootstrap line's taps and frame; crossed by a second line at right angles if a rule says
        the first barely felt the object (the one that felt more is kept); or a rule's word to start
        again tapping deeper."""
        start = self.state
        taps = [self._tap(p, Phase.BOOTSTRAP_LINE, 0) for p in poses]
        state, frame, reverse = core.orient(start, descent, _norms(taps), reference_norm)
        assert state.levels is not None
        verdict = core.after_bootstrap_line(self.policy, state.levels, sigma_n_px, 0, start)
        if isinstance(verdict, CrossLine):
            log.info("bootstrap: %s; crossing it at right angles", verdict.reason)
            across = geo.left_normal(descent)
            poses = core.line_through_start(start, self.policy, across)
            cross = [self._tap(p, Phase.BOOTSTRAP_LINE, 0) for p in poses]
            state2, frame2, reverse2 = core.orient(start, across, _norms(cross), reference_norm)
            assert state2.levels is not None
            if state2.levels.contrast(1.0) > state.levels.contrast(1.0):
                state, frame, reverse, taps = state2, frame2, reverse2, cross
            assert state.levels is not None
            verdict = core.after_bootstrap_line(self.policy, state.levels, sigma_n_px, 1, start)
        self.state = state.replace(taps=self.state.taps)
        if isinstance(verdict, Stop):
            raise RunStopped(verdict)
        if isinstance(verdict, Deepen):
            return verdict
        return taps, frame, reverse

    def _deepen(self, deepen: Deepen, judged: bool) -> None:
        """Start again where this start began, with a fresh model, every tap pressing to the new depth
        (``judged``: the start was judged where it is, and is not judged again)."""
        log.info("bootstrap: %s", deepen.reason)
        self._deepened = deepen.reason
        self.model.reset()
        self.state = core.deepen(self.state, self.policy, deepen.depth_mm, judged)
        self._bootstrap()

    def _depth_said(self) -> dict[str, object]:
        """The run's tap depth and why, for the record, once a rule deepened the taps (else nothing)."""
        if self.state.tap_depth_mm is None:
            return {}
        return {"tap_depth_mm": self.state.tap_depth_mm, "deepened": self._deepened}

    def _after_step(self) -> None:
        """Start again beside the start if a rule says the first steps show it was a corner (tried once)."""
        recentre = core.after_step(self.state, self.policy)
        if recentre is not None:
            self.state = core.keep_start_line(self.state, None)
            self._recentre(recentre)

    def _recentre(self, recentre: Recentre) -> bool:
        """Start again (bootstrap included), with a fresh model, on the straight edge that leaves the corner;
        False (carry on as before) if a line beside it did not cross it or the edge is not straight."""
        step, lines = self.state.steps, recentre.retakes + 1
        log.info("%s; finding the edge that leaves it", recentre.reason)
        rough = self._centred_line(core.rough_aside(recentre), step, -0.75 * recentre.asides_mm[0], lines)
        if rough is None:
            log.info("the line beside the corner did not cross the edge; trying a right-angled corner's edge")
        direction = core.rough_direction(recentre, None if rough is None else rough.crossing_mm)
        beside: list[CornerLine] = []
        for i in range(len(recentre.asides_mm)):
            crossed = self._centred_line(core.across(recentre, direction, i), step,
                                         beside[-1].crossing_mm if beside else 0.0, lines)
            if crossed is None and len(beside) >= 3:
                break  # the edge ends before this line: the nearer ones suffice
            if crossed is None:
                log.warning("a line across the edge beside the corner did not cross it; carrying on")
                return False
            beside.append(crossed)
        crossings = [line.crossing_mm for line in beside]
        start = core.start_beside_corner(recentre, direction, crossings)
        if start is None:
            log.warning("the edge beside the corner is not straight (crossings %s mm); carrying on",
                        [round(c, 1) for c in crossings])
            return False
        self._start_beside(recentre, start, beside, step)
        return True

    def _start_beside(self, recentre: Recentre, start: Pose, beside: list[CornerLine], step: int) -> None:
        """Start again at the start found beside the corner; with the rule's ``reread``, read it again
        first against reference taps taken there (``core.reread_start``), kept if it stays."""
        if not recentre.reread:
            self._start_again(recentre.reason, start)
            return
        refs = [self._tap(start, Phase.REFERENCE, step) for _ in range(core.reference_taps(self.policy))]
        reference = core.calibrate(self.policy, [t.taxels for t in refs]).reference
        better = core.reread_start(recentre, beside, reference)
        if better is None:
            log.info("the start beside the corner, read again against a reference taken there, stays")
            self._start_again(recentre.reason, start, refs)
            return
        log.info("the start beside the corner, read again against a reference taken there, moves %.2f mm",
                 math.hypot(better.x_mm - start.x_mm, better.y_mm - start.y_mm))
        self._start_again(recentre.reason, better, first_read=start)

    def _start_again(self, reason: str, start: Pose, refs: list[TapSample] | None = None,
                     first_read: Pose | None = None) -> None:
        """Start the trace again at ``start`` with a fresh model (the bootstrap included; ``refs``:
        reference taps already taken there; ``first_read``: where the start was first put, if read
        again)."""
        self.rec.restart(self.state.steps, reason, start, first_read)
        self.model.reset()
        self.state = core.restart(self.state, self.policy, start)
        self._bootstrap(refs)

    def _centred_line(self, frame: Frame, step: int, offset: float, lines: int) -> CornerLine | None:
        """The line across the edge at ``frame``, centred ``offset`` mm along its normal, with where its pin
        energy centres it; moved half its width toward the edge while it does not cross it (at most
        ``lines`` lines; None if none crossed). Every line is kept in the record, not in the model."""
        for _ in range(lines):
            taps = [self._tap(p, Phase.RECENTRE, step) for p in core.line_poses(self.policy, frame, offset)]
            positions = core.positions_along(frame, [t.commanded for t in taps], [t.reached for t in taps])
            found = core.centre_line(self.state, positions, _norms(taps))
            contact = Contact.EDGE if found.centre_mm is not None else (
                Contact.ALL if found.shift > 0 else Contact.NONE)
            self.rec.line(step, Phase.RECENTRE, [self._entry(t) for t in taps], frame, positions,
                          offset if found.centre_mm is None else found.centre_mm, contact=contact,
                          bracketed=found.centre_mm is not None)
            if found.centre_mm is not None:
                return CornerLine(frame, positions, np.array([t.taxels for t in taps]), found.centre_mm)
            if not found.shift:
                return None
            offset += found.shift * self.policy.settings.line_half_width_mm
        return None

    # Algorithms 1 and 2 --------------------------------------------------------------------------------
    def _step(self, frame: Frame) -> None:
        """One Localisation at ``frame``, retried turned toward the object while a rule says so."""
        attempts = core.step_attempts(self.policy)
        for attempt in range(attempts):
            if self._localise(frame, self.state.steps, final=attempt == attempts - 1):
                return
            turn = core.turned(self.state, self.policy, attempt)
            self._go(turn)
            frame = turn.frame

    # Algorithm 3 ---------------------------------------------------------------------------------------
    def _localise(self, frame: Frame, step: int, *, final: bool) -> bool:
        """Tap, correct, and accept an edge or collect a line; False if the step should turn instead."""
        tap = self._tap(frame.pose(), Phase.LOCALISE, step)
        pred = self._predict(tap)
        corrections = 0
        earlier: list[np.ndarray] = []
        while True:
            norm = float(np.linalg.norm(tap.taxels))
            action = core.after_prediction(self.state, self.policy, frame, tap.reached, pred.r_mm,
                                           pred.r_sd_mm, norm, corrections, final, earlier)
            if isinstance(action, Correct):
                earlier.append(core.tap_edge(self.policy, frame, tap.reached, pred.r_mm))
                tap = self._tap(action.pose, Phase.LOCALISE, step)
                pred = self._predict(tap)
                corrections += 1
                continue
            break
        if isinstance(action, Turn):
            log.info("step %d: %s; turning toward the object", step, action.reason)
            return False
        if isinstance(action, AcceptEdge):
            self._accept(action.point, step, action.source)
        else:
            assert isinstance(action, CollectLine)
            edge = self._line(frame, step, Phase.LINE, final=final)
            if edge is None:
                return False
            self._accept(edge, step)
        self._report("localise")
        return True

    def _line(self, frame: Frame, step: int, phase: Phase, *, final: bool,
              taken: list[TapSample] | None = None) -> np.ndarray | None:
        """Lines across the edge until the core accepts an edge (returned) or turns the step (None)."""
        centre = 0.0
        attempt = 0
        tried: list[float] = []
        while True:
            stop = core.line_allowed(self.state, self.policy, step)
            if stop is not None:
                raise RunStopped(stop)
            taps = taken if attempt == 0 and taken else [
                self._tap(p, phase, step) for p in core.line_poses(self.policy, frame, centre)]
            outcome = replace(self._offer(frame, step, phase, taps, centre, attempt), tried_mm=tuple(tried),
                              step=step)
            if phase is Phase.LINE:
                self.state = core.line_taken(self.state, step, outcome.contact)
            action = core.after_line(self.policy, outcome, attempt, final)
            if isinstance(action, AcceptEdge):
                return action.point
            if isinstance(action, Turn):
                log.info("step %d: %s; turning toward the object", step, action.reason)
                return None
            assert isinstance(action, Retake)
            log.info("step %d: line edge at %.1f mm not bracketed (contact %s); retaking centred at %.1f mm",
                     step, outcome.edge_mm, outcome.contact, action.centre_mm)
            tried.append(centre)
            centre, attempt = action.centre_mm, attempt + 1

    def _offer(self, frame: Frame, step: int, phase: Phase, taps: list[TapSample],
               centre: float, attempt: int) -> LineOutcome:
        """Show the line to the core (and, if it asks, to the model) and record what became of it."""
        entries = [self._entry(t) for t in taps]
        positions = core.positions_along(frame, [t.commanded for t in taps], [t.reached for t in taps])
        taxels = np.stack([t.taxels for t in taps])
        view = core.line_view(self.state, self.policy, positions, taxels, phase, attempt)
        verdict = core.judge_line(self.policy, view)
        half = self.policy.settings.line_half_width_mm
        if isinstance(verdict, KeepOut):
            log.info("step %d: %s (contact %s); not given to the model", step, verdict.reason,
                     verdict.contact or "not judged")
            self.rec.line(step, phase, entries, frame, positions, verdict.edge_mm, contact=verdict.contact)
            return LineOutcome(frame, verdict.edge_mm, False, verdict.contact, centre, half)
        contact = core.line_contact(self.policy, view)
        if isinstance(verdict, LabelLine):
            explained = self._explained(view, taxels, positions, verdict)
            if explained is not None:
                self.rec.line(step, phase, entries, frame, positions, explained.edge_mm, contact=contact,
                              bracketed=True)
                return LineOutcome(frame, explained.edge_mm, True, contact, centre, half)
        return self._add(frame, step, phase, entries, view, taxels, contact, centre)

    def _explained(self, view: LineView, taxels: np.ndarray, positions: np.ndarray,
                   ask: LabelLine) -> Explained | None:
        with self.rec.timed("predict"):
            labels = self.model.label_line(taxels, positions, predict_within_mm=ask.predict_within_mm)
        verdict = core.judge_labels(self.policy, view, labels.edge_mm, labels.bracketed, labels.r_mm,
                                    labels.predicted_r_mm)
        if isinstance(verdict, Explained):
            log.info("the model already explains the line (edge at %.1f mm); not added", verdict.edge_mm)
            return verdict
        assert isinstance(verdict, AddLine)
        return None

    def _add(self, frame: Frame, step: int, phase: Phase, entries: list[TapRecord], view: LineView,
             taxels: np.ndarray, contact: Contact, centre: float) -> LineOutcome:
        """Give the line to the model, its edge placed by a rule (a line at a step) or by the model."""
        positions = view.positions_mm
        edge = core.line_edge(self.policy, view) if phase is Phase.LINE else None
        try:
            with self.rec.timed("add_line"):
                res = self.model.add_line(taxels, positions, edge)
        except (Conflict, RemoteError) as exc:
            if isinstance(exc, RemoteError) and exc.code != Conflict.code:
                raise
            log.warning("step %d: the model refused the line: %s", step, exc)
            labels = self.model.label_line(taxels, positions, predict_within_mm=None)
            self.rec.line(step, phase, entries, frame, positions, labels.edge_mm, contact=contact)
            return LineOutcome(frame, labels.edge_mm, False, contact, centre,
                               self.policy.settings.line_half_width_mm)
        self.state = self.state.replace(lines_offered=self.state.lines_offered + 1,
                                        lines_added=self.state.lines_added + int(res.added),
                                        model_taps=self.state.model_taps + (res.n_taps if res.added else 0))
        if phase is Phase.BOOTSTRAP_LINE:
            self.state = core.start_energy(self.state, view)
        self.rec.line(step, phase, entries, frame, positions, res.edge_mm, contact=contact,
                      bracketed=bool(res.bracketed), added=bool(res.added), revision=int(res.revision),
                      phi=float(res.phi), labels="" if edge is None else "energy")
        return LineOutcome(frame, float(res.edge_mm), bool(res.bracketed), contact, centre,
                           self.policy.settings.line_half_width_mm)

    # carrying out ---------------------------------------------------------------------------------------
    def _go(self, explore: Explore) -> None:
        """Take the exploration's state, unwinding the sensor first if the core says so."""
        if explore.unwind_turns:
            log.info("unwinding the sensor by %+d turn(s) before θ = %.0f°", explore.unwind_turns,
                     math.degrees(explore.frame.theta))
            with self.rec.timed("unwind"):
                self.rig.unwind(explore.unwind_turns)
        self.state = explore.state

    def _tap(self, pose: Pose, phase: Phase, step: int) -> TapSample:
        stop = core.tap_allowed(self.state, self.policy)
        if stop is not None:
            raise RunStopped(stop)
        retries = self.policy.settings.tap_retries
        for attempt in range(retries + 1):
            try:
                with self.rec.timed("taps"):
                    sample = self.rig.tap(pose, core.tap_depth(self.state, self.policy))
                break
            except EdgetraceError as exc:
                if exc.code not in UNREADABLE or attempt == retries:
                    raise
                log.warning("tap at (%.1f, %.1f) mm could not be read (%s); taking it again", pose.x_mm,
                            pose.y_mm, exc)
        self.rec.tap(sample, pose, phase, step)
        self.state = self.state.replace(taps=self.state.taps + 1)
        return sample

    def _entry(self, sample: TapSample) -> TapRecord:
        return next(t for t in reversed(self.record.taps) if t.tap_id == sample.tap_id)

    def _predict(self, sample: TapSample) -> Prediction:
        with self.rec.timed("predict"):
            pred = self.model.predict(sample.taxels)
        self.rec.prediction(pred.r_mm, pred.phi, pred.r_sd_mm, pred.revision)
        stop = core.finite_prediction(pred.r_mm, len(self.record.taps) - 1)
        if stop is not None:
            raise RunStopped(stop)
        return pred

    def _accept(self, point: np.ndarray, step: int, source: EdgeSource = EdgeSource.LINE) -> None:
        self.state = self.state.with_edge(point)
        self.rec.edge(point, step, source)

    def _report(self, phase: str, *, done: bool = False) -> None:
        if self.on_progress is None:
            return
        edge = (float(self.state.edges[-1][0]), float(self.state.edges[-1][1])) if self.state.edges else None
        self.on_progress(Progress(step=self.record.steps, taps=len(self.record.taps),
                                  lines_added=self.record.lines_added, edge=edge, phase=phase, done=done,
                                  reason=self.record.reason if done else ""))
