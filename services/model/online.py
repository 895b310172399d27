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

from services.model import labelling
from services.model.dataset import check_line, check_taxels
from services.model.dissimilarity import locate_edge
from services.model.predict import Estimate, Predictor
from services.model.settings import ModelSettings
from services.model.state import ModelState
from shared.errors import Conflict, MessageError
from shared.model_messages import LineRecord, ModelInfo

Persist = Callable[[str, bytes], None]


@dataclass(frozen=True)
class LineResult:
    """How ``add_line`` labelled a line: edge position (mm, in the line's positions), its φ (after the
    refit; NaN when not added), whether the line bracketed the edge and was added, the revision after."""

    edge_mm: float
    phi: float
    bracketed: bool
    added: bool
    revision: int
    n_taps: int
    r_mm: np.ndarray
    dissimilarity: np.ndarray


@dataclass(frozen=True)
class Prediction:
    """(r mm, φ) of a tap, the r standard deviation (mm), the revision used, and the log density reached."""

    r_mm: float
    phi: float
    r_sd_mm: float
    revision: int
    log_density: float = 0.0


@dataclass(frozen=True)
class _Live:
    state: ModelState
    predictor: Predictor | None


class OnlineModel:
    """One GP-LVM sensor model: ``set_reference`` once, ``add_line`` as lines arrive, ``predict`` any time."""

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
    def has_reference(self) -> bool:
        return self._live is not None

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

    def add_line(self, taxels: object, positions_mm: object) -> LineResult:
        """Label a line of taps by dissimilarity to the reference, find its φ, refit, and add it —
        unless the line does not bracket the edge (then reported, and added only if the settings say so)."""
        y, p = check_line(taxels, positions_mm)
        with self._lock:
            live = self._current()
            state = live.state
            edge = locate_edge(y, p, state.reference)
            r_mm = p - edge.edge_mm
            if not (edge.bracketed or self.settings.add_unbracketed):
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

    def predict(self, taxels: object) -> Prediction:
        """(r, φ) of one tap at the maximum of its predictive density under the current revision."""
        y = check_taxels(taxels)
        live = self._ready()
        assert live.predictor is not None
        return _prediction(live.predictor.estimate(y), live.state.revision)

    def predict_batch(self, taxels: object) -> list[Prediction]:
        """``predict`` for every row of a k×254 array, all under one revision."""
        y = check_taxels(taxels, rows=True)
        live = self._ready()
        assert live.predictor is not None
        return [_prediction(e, live.state.revision) for e in live.predictor.estimate_batch(y)]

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
