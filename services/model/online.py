"""OnlineModel: the GP-LVM learnt online from one reference tap and lines of taps, safe to share by threads.

Every change builds a complete new revision — state, then its document, then the state decoded back from
that document and its Predictor — calls ``persist(name, document)`` (the store writes it before any reply),
and only then swaps it in. So readers see the old or the new revision, never a half-updated one, and a
model reloaded from its file predicts exactly (to the bit) what the live one did. Changes are serialised
by a lock; predictions read the current revision without waiting for one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from edgetrace.services.model import labelling
from edgetrace.services.model.dataset import (
    check_distance,
    check_line,
    check_position,
    check_taxels,
    check_width,
)
from edgetrace.services.model.dissimilarity import EdgeEstimate, given_edge, known_edge, locate_edge
from edgetrace.services.model.predict import Estimate, Predictor
from edgetrace.services.model.results import LineLabels, LineResult, Prediction
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.state import ModelState
from edgetrace.shared.errors import Conflict, MessageError
from edgetrace.shared.model_messages import LineRecord, ModelInfo

Persist = Callable[[str, bytes], None]
Labeller = Callable[[np.ndarray, np.ndarray, np.ndarray], EdgeEstimate]


@dataclass(frozen=True)
class _Live:
    state: ModelState
    predictor: Predictor | None


class OnlineModel:
    """One GP-LVM sensor model: ``set_reference`` once, ``add_line`` (or ``add_labelled_line``) as lines
    arrive, ``predict`` and ``label_line`` (a dry run of add_line's labelling) any time."""

    def __init__(self, settings: ModelSettings | None = None, *, name: str = "model",
                 persist: Persist | None = None) -> None:
        self.settings = settings or ModelSettings()
        self.name = name
        self._persist = persist
        self._lock = threading.Lock()
        self._live: _Live | None = None

    @classmethod
    def from_document(cls, document: bytes, settings: ModelSettings | None = None, *, name: str | None = None,
                      persist: Persist | None = None) -> OnlineModel:
        """A model loaded from a ModelDocument (raises MessageError if it is malformed)."""
        state = ModelState.from_document(document, name)
        model = cls(settings, name=state.name, persist=persist)
        model._live = model._build(state)
        return model

    @property
    def revision(self) -> int:
        return self._current().state.revision

    @property
    def n_taxels(self) -> int:
        """Taxels per tap of this model: its reference tap's count (2 × pins)."""
        return int(self._current().state.reference.shape[0])

    def to_document(self) -> bytes:
        return self._current().state.to_document()

    def info(self) -> ModelInfo:
        return self._current().state.info()

    def set_reference(self, taxels: object, sigma_n: float | None = None) -> int:
        """Start the model from its single labelled tap (r = 0, φ = 0); returns the revision (1)."""
        ref = check_taxels(taxels)
        with self._lock:
            if self._live is not None:
                raise Conflict(f"model {self.name!r} already has a reference; reset it first")
            self._commit(ModelState.new(self.name, ref, sigma_n or self.settings.sigma_n, time.time()))
        return 1

    def reset(self) -> None:
        """Forget everything, reference included, so ``set_reference`` may start the model again."""
        with self._lock:
            self._live = None

    def add_line(self, taxels: object, positions_mm: object, edge_mm: object = None) -> LineResult:
        """Label a line of taps by dissimilarity to the reference (or with its edge at ``edge_mm`` along
        it, if the caller found the edge otherwise), find its φ, refit, and add it — unless the line does
        not bracket the edge (then reported, and added only if the settings say so)."""
        y, p = self._line(taxels, positions_mm)
        given = check_position(edge_mm, "edge_mm")
        label = locate_edge if given is None else given_edge(given)
        return self._add(y, p, label, require_bracket=not self.settings.add_unbracketed)

    def add_labelled_line(self, taxels: object, r_mm: object) -> LineResult:
        """Add a line whose r labels are known (taps at known offsets from the edge, increasing, mm; the
        paper's offline dataset): r is kept as given, φ is searched and everything refitted as in
        ``add_line``; always added (``bracketed`` says whether the labels change sign)."""
        y, r = self._line(taxels, r_mm, "r_mm")
        return self._add(y, r, known_edge, require_bracket=False)

    def label_line(self, taxels: object, positions_mm: object, *,
                   predict_within_mm: float | None = None) -> LineLabels:
        """How ``add_line`` would label a line, without changing the model: the edge by dissimilarity to
        the reference, each tap's r, and — for taps with |r| ≤ ``predict_within_mm`` — the r that
        ``predict`` gives (NaN for the others, and for all while the model has no line), one revision."""
        y, p = self._line(taxels, positions_mm)
        within = check_distance(predict_within_mm, "predict_within_mm")
        live = self._current()
        edge = locate_edge(y, p, live.state.reference)
        r_mm = p - edge.edge_mm
        predicted = np.full(len(p), np.nan)
        if within is not None and live.predictor is not None:
            for i in np.flatnonzero(np.abs(r_mm) <= within):
                predicted[i] = _prediction(live.predictor.estimate(y[i]), live.state.revision).r_mm
        return LineLabels(edge.edge_mm, edge.bracketed, r_mm, predicted, live.state.revision,
                          edge.dissimilarity)

    def predict(self, taxels: object) -> Prediction:
        """(r, φ) of one tap at the maximum of its predictive density under the current revision."""
        y = check_taxels(taxels)
        live = self._ready()
        check_width(y, live.state.data.d)
        assert live.predictor is not None
        return _prediction(live.predictor.estimate(y), live.state.revision)

    def predict_batch(self, taxels: object) -> list[Prediction]:
        """``predict`` for every row of a k×D array (D = ``n_taxels``), all under one revision."""
        y = check_taxels(taxels, rows=True)
        live = self._ready()
        check_width(y, live.state.data.d)
        assert live.predictor is not None
        return [_prediction(e, live.state.revision) for e in live.predictor.estimate_batch(y)]

    def _line(self, taxels: object, positions: object,
              name: str = "positions_mm") -> tuple[np.ndarray, np.ndarray]:
        """A checked line whose taps have this model's taxel count (Conflict before a reference)."""
        y, p = check_line(taxels, positions, name)
        check_width(y, self.n_taxels)
        return y, p

    def _add(self, y: np.ndarray, p: np.ndarray, label: Labeller, *, require_bracket: bool) -> LineResult:
        """The one path of a line into the model: ``label(taxels, positions, reference)`` places the edge
        (r = position − edge); φ is searched and θ and every φ refitted; a new revision is committed —
        unless ``require_bracket`` and the line does not bracket the edge (then nothing changes)."""
        with self._lock:
            live = self._current()
            state = live.state
            edge = label(y, p, state.reference)
            r_mm = p - edge.edge_mm
            if require_bracket and not edge.bracketed:
                return LineResult(edge.edge_mm, float("nan"), False, False, state.revision, len(p), r_mm,
                                  edge.dissimilarity)
            lab = labelling.add_line(state.data, state.hyper, state.line_phi, state.sigma_n, y, p, edge,
                                     live.predictor)
            now = time.time()
            old = [LineRecord(phi=float(phi), edge_mm=rec.edge_mm, bracketed=rec.bracketed, taps=rec.taps,
                              added_s=rec.added_s)
                   for rec, phi in zip(state.lines, lab.fit.line_phi[:-1], strict=True)]
            new = LineRecord(phi=float(lab.fit.line_phi[-1]), edge_mm=edge.edge_mm, bracketed=edge.bracketed,
                             taps=len(p), added_s=now)
            after = self._commit(ModelState(state.name, state.sigma_n, lab.data, lab.fit.hyper, (*old, new),
                                           state.revision + 1, state.created_s, now))
        return LineResult(edge.edge_mm, new.phi, edge.bracketed, True, after.state.revision, len(p), r_mm,
                          edge.dissimilarity)

    def _current(self) -> _Live:
        live = self._live
        if live is None:
            raise Conflict(f"model {self.name!r} has no reference tap yet; set_reference first")
        return live

    def _ready(self) -> _Live:
        live = self._current()
        if live.predictor is None:
            raise Conflict(f"model {self.name!r} has only its reference tap; add a line before predicting")
        return live

    def _build(self, state: ModelState) -> _Live:
        if state.hyper is None:
            return _Live(state, None)
        return _Live(state, Predictor.build(state.hyper, state.sigma_n, state.data, self.settings.r_range_mm))

    def _commit(self, state: ModelState) -> _Live:
        """Persist the new revision, then swap it in (the caller holds the lock)."""
        document = state.to_document()
        try:
            live = self._build(ModelState.from_document(document))
        except MessageError as exc:
            raise MessageError(f"the new revision did not survive its own document: {exc}") from exc
        if self._persist is not None:
            self._persist(self.name, document)
        self._live = live
        return live


def _prediction(e: Estimate, revision: int) -> Prediction:
    return Prediction(e.r_mm, e.phi, e.r_sd_mm, revision, e.log_density)
