"""ModelClient: the model server's operations over zenoh, with the shapes of OnlineModel's.

    with Bus(BusConfig.from_env()) as bus:
        model = ModelClient(bus, "sim-circle")
        model.set_reference(taxels)
        line = model.add_line(line_taxels, positions_mm)          # LineResult
        labels = model.label_line(line_taxels, positions_mm, predict_within_mm=5.0)  # LineLabels, a dry run
        p = model.predict(taxels)           # Prediction(r_mm, phi, r_sd_mm, revision, log_density)

It returns the types OnlineModel returns (services/model/results.py), so a caller takes either.
Errors come back as edgetrace.shared.errors.RemoteError carrying the server's code (not_found, conflict,
bad_message…).
"""

from __future__ import annotations

import builtins
from typing import Any, TypeVar

import numpy as np

from edgetrace.services.model.results import LineLabels, LineResult, Prediction
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import MessageError
from edgetrace.shared.keys import ModelOp
from edgetrace.shared.messages import Array, Message
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ExportReply,
    ImportRequest,
    LabelLineRequest,
    LabelsReply,
    LineReply,
    ModelInfo,
    ModelList,
    PredictBatchRequest,
    PredictionBatchReply,
    PredictionReply,
    PredictRequest,
    ResetReply,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import Empty

M = TypeVar("M", bound=Message)
QUICK_S = 10.0
FIT_S = 120.0


class ModelClient:
    """One named model on the model server."""

    def __init__(self, bus: Bus, name: str) -> None:
        self.bus = bus
        self.name = keys.check_name(name, "model name")

    @staticmethod
    def list(bus: Bus, timeout_s: float = QUICK_S) -> ModelList:
        """Every model the server holds, and any store file it could not load."""
        return bus.request(keys.models_list(), Empty(), ModelList, timeout_s=timeout_s)

    def _key(self, op: ModelOp) -> str:
        return keys.model(self.name, op)

    def set_reference(self, taxels: np.ndarray, sigma_n: float | None = None) -> ModelInfo:
        req = _checked(SetReferenceRequest, taxels=Array.of(np.asarray(taxels, dtype=np.float64)),
                       sigma_n=sigma_n)
        return self.bus.request(self._key(ModelOp.SET_REFERENCE), req, ModelInfo, timeout_s=QUICK_S)

    def add_line(self, taxels: np.ndarray, positions_mm: np.ndarray, edge_mm: float | None = None,
                 timeout_s: float = FIT_S) -> LineResult:
        req = _checked(AddLineRequest, taxels=Array.of(np.asarray(taxels, dtype=np.float64)),
                       positions_mm=Array.of(np.asarray(positions_mm, dtype=np.float64)),
                       edge_mm=None if edge_mm is None else float(edge_mm))
        r = self.bus.request(self._key(ModelOp.ADD_LINE), req, LineReply, timeout_s=timeout_s)
        return LineResult(r.edge_mm, r.phi, r.bracketed, r.added, r.revision, r.n_taps,
                          np.array(r.r_mm.numpy()), np.array(r.dissimilarity.numpy()))

    def label_line(self, taxels: np.ndarray, positions_mm: np.ndarray, *,
                   predict_within_mm: float | None = None, timeout_s: float = FIT_S) -> LineLabels:
        """How add_line would label the line, without changing the model (OnlineModel.label_line)."""
        req = _checked(LabelLineRequest, taxels=Array.of(np.asarray(taxels, dtype=np.float64)),
                       positions_mm=Array.of(np.asarray(positions_mm, dtype=np.float64)),
                       predict_within_mm=predict_within_mm)
        r = self.bus.request(self._key(ModelOp.LABEL_LINE), req, LabelsReply, timeout_s=timeout_s)
        return LineLabels(r.edge_mm, r.bracketed, np.array(r.r_mm.numpy()),
                          np.array(r.predicted_r_mm.numpy()), r.revision, np.array(r.dissimilarity.numpy()))

    def predict(self, taxels: np.ndarray) -> Prediction:
        req = _checked(PredictRequest, taxels=Array.of(np.asarray(taxels, dtype=np.float64)))
        r = self.bus.request(self._key(ModelOp.PREDICT), req, PredictionReply, timeout_s=QUICK_S)
        return Prediction(r.r_mm, r.phi, r.r_sd_mm, r.revision, r.log_density)

    def predict_batch(self, taxels: np.ndarray, timeout_s: float = FIT_S) -> builtins.list[Prediction]:
        req = _checked(PredictBatchRequest, taxels=Array.of(np.asarray(taxels, dtype=np.float64)))
        r = self.bus.request(self._key(ModelOp.PREDICT_BATCH), req, PredictionBatchReply, timeout_s=timeout_s)
        cols = [r.r_mm.numpy(), r.phi.numpy(), r.r_sd_mm.numpy(), r.log_density.numpy()]
        return [Prediction(float(a), float(b), float(c), r.revision, float(d))
                for a, b, c, d in zip(*cols, strict=True)]

    def info(self) -> ModelInfo:
        return self.bus.request(self._key(ModelOp.INFO), Empty(), ModelInfo, timeout_s=QUICK_S)

    def export(self) -> bytes:
        """The model as one ModelDocument (msgpack bytes)."""
        return self.bus.request(self._key(ModelOp.EXPORT), Empty(), ExportReply, timeout_s=FIT_S).document

    def import_(self, document: bytes, replace: bool = False) -> ModelInfo:
        req = ImportRequest(document=document, replace=replace)
        return self.bus.request(self._key(ModelOp.IMPORT), req, ModelInfo, timeout_s=FIT_S)

    def reset(self) -> ResetReply:
        """Remove the model and its file."""
        return self.bus.request(self._key(ModelOp.RESET), Empty(), ResetReply, timeout_s=QUICK_S)


def _checked(kind: type[M], **fields: Any) -> M:
    """Build a request, turning its validation error into the MessageError the server would reply."""
    try:
        return kind(**fields)
    except ValueError as exc:
        raise MessageError(str(exc), field=str(exc).split(" ", 1)[0]) from exc
