"""The model server: every model of the store, one queryable per operation (``keys.model("*", op)``).

Changes to one model (set_reference, add_line, import, reset) are serialised by a per-model lock and
written to the store before the reply; predict, info and export read the model's current revision,
an immutable value, so a predict during an add_line sees the old or the new revision. A store file that
failed to load blocks its name (every request on it is refused with the reason) until it is moved or fixed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from services.model.online import OnlineModel
from services.model.settings import ModelSettings
from services.model.store import SUFFIX, ModelStore
from shared import keys
from shared.bus import DEFAULT_MAX_BYTES, Bus
from shared.errors import Conflict, EdgetraceError, NotFound
from shared.keys import ModelOp
from shared.messages import Array, Message
from shared.model_messages import (
    ADD_LINE_MAX_BYTES,
    IMPORT_MAX_BYTES,
    MAX_MODEL_TAPS,
    PREDICT_BATCH_MAX_BYTES,
    AddLineRequest,
    ExportReply,
    ImportRequest,
    LineReply,
    ModelInfo,
    ModelList,
    PredictBatchRequest,
    PredictionBatchReply,
    PredictionReply,
    PredictRequest,
    ResetReply,
    SetReferenceRequest,
    StoreProblem,
)
from shared.rig_messages import Empty

log = logging.getLogger(__name__)


class ModelServer:
    """The models of one store folder, by name; each method answers one operation."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        self.settings = settings or ModelSettings.from_env()
        self.store = ModelStore(self.settings.store_dir)
        self._models: dict[str, OnlineModel] = {}
        self._problems: dict[str, StoreProblem] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._registry = threading.Lock()
        self._load_all()

    def _load_all(self) -> None:
        for path in sorted(self.store.folder.glob(f"*{SUFFIX}")):
            name = path.name[: -len(SUFFIX)]
            try:
                keys.check_name(name, "model file name")
                self._models[name] = OnlineModel.from_document(
                    path.read_bytes(), self.settings, name=name, persist=self.store.save)
            except (OSError, EdgetraceError) as exc:
                self._problems[name] = StoreProblem(file=str(path), error=str(exc))
                log.error("model file %s could not be loaded and is left in place: %s", path, exc)
        log.info("loaded %d models from %s (%d unreadable)", len(self._models), self.store.folder,
                 len(self._problems))

    def lock(self, name: str) -> threading.Lock:
        with self._registry:
            return self._locks.setdefault(name, threading.Lock())

    def model(self, name: str) -> OnlineModel:
        """The model called ``name``, or NotFound / Conflict (its file failed to load)."""
        self._check_loadable(name)
        model = self._models.get(name)
        if model is None:
            raise NotFound(f"no model named {name!r}; set_reference creates one", field="name")
        return model

    def _check_loadable(self, name: str) -> None:
        problem = self._problems.get(name)
        if problem is not None:
            raise Conflict(f"store file {problem.file} of model {name!r} could not be loaded "
                           f"({problem.error}); it was left in place: move or repair it, then restart",
                           field="name")

    def set_reference(self, name: str, req: SetReferenceRequest) -> ModelInfo:
        with self.lock(name):
            self._check_loadable(name)
            if name in self._models:
                raise Conflict(f"model {name!r} already has a reference; reset it first", field="name")
            model = OnlineModel(self.settings, name=name, persist=self.store.save)
            model.set_reference(req.taxels.numpy(), req.sigma_n)
            self._models[name] = model
            return model.info()

    def add_line(self, name: str, req: AddLineRequest) -> LineReply:
        with self.lock(name):
            model = self.model(name)
            have, more = model.info().n_taps, req.taxels.shape[0]
            if have + more > MAX_MODEL_TAPS:
                raise Conflict(f"model {name!r} holds {have} taps; {more} more would pass the limit of "
                               f"{MAX_MODEL_TAPS} taps per model", field="taxels")
            res = model.add_line(req.taxels.numpy(), req.positions_mm.numpy())
        return LineReply(edge_mm=res.edge_mm, phi=res.phi, bracketed=res.bracketed, added=res.added,
                         revision=res.revision, n_taps=res.n_taps, r_mm=Array.of(res.r_mm),
                         dissimilarity=Array.of(res.dissimilarity))

    def predict(self, name: str, req: PredictRequest) -> PredictionReply:
        p = self.model(name).predict(req.taxels.numpy())
        return PredictionReply(r_mm=p.r_mm, phi=p.phi, r_sd_mm=p.r_sd_mm, revision=p.revision,
                               log_density=p.log_density)

    def predict_batch(self, name: str, req: PredictBatchRequest) -> PredictionBatchReply:
        preds = self.model(name).predict_batch(req.taxels.numpy())
        revision = preds[0].revision if preds else self.model(name).revision
        def column(field: str) -> Array:
            return Array.of(np.array([getattr(p, field) for p in preds], dtype=np.float64))

        return PredictionBatchReply(r_mm=column("r_mm"), phi=column("phi"), r_sd_mm=column("r_sd_mm"),
                                    log_density=column("log_density"), revision=revision)

    def info(self, name: str, _req: Empty) -> ModelInfo:
        return self.model(name).info()

    def export(self, name: str, _req: Empty) -> ExportReply:
        return ExportReply(document=self.model(name).to_document())

    def import_(self, name: str, req: ImportRequest) -> ModelInfo:
        with self.lock(name):
            self._check_loadable(name)
            model = OnlineModel.from_document(req.document, self.settings, name=name, persist=self.store.save)
            if name in self._models and not req.replace:
                raise Conflict(f"model {name!r} exists; import with replace to overwrite it", field="name")
            self.store.save(name, model.to_document())
            self._models[name] = model
            return model.info()

    def reset(self, name: str, _req: Empty) -> ResetReply:
        with self.lock(name):
            self._check_loadable(name)
            existed = self._models.pop(name, None) is not None
            removed = self.store.delete(name)
            return ResetReply(name=name, removed=existed or removed)

    def list(self, _req: Empty) -> ModelList:
        models = [m.info() for _, m in sorted(self._models.items())]
        return ModelList(models=models, problems=[p for _, p in sorted(self._problems.items())])

    def declare(self, bus: Bus) -> None:
        """One queryable per operation, for every model name, plus the list. The four that change a model
        act only on an explicit request sent to one model's key; each has its payload limit."""
        ops: dict[ModelOp, tuple[type[Any], Callable[[str, Any], Message], bool, int]] = {
            ModelOp.SET_REFERENCE: (SetReferenceRequest, self.set_reference, True, DEFAULT_MAX_BYTES),
            ModelOp.ADD_LINE: (AddLineRequest, self.add_line, True, ADD_LINE_MAX_BYTES),
            ModelOp.PREDICT: (PredictRequest, self.predict, False, DEFAULT_MAX_BYTES),
            ModelOp.PREDICT_BATCH: (PredictBatchRequest, self.predict_batch, False, PREDICT_BATCH_MAX_BYTES),
            ModelOp.INFO: (Empty, self.info, False, DEFAULT_MAX_BYTES),
            ModelOp.EXPORT: (Empty, self.export, False, DEFAULT_MAX_BYTES),
            ModelOp.IMPORT: (ImportRequest, self.import_, True, IMPORT_MAX_BYTES),
            ModelOp.RESET: (Empty, self.reset, True, DEFAULT_MAX_BYTES),
        }
        for op, (kind, handler, side_effect, max_bytes) in ops.items():
            bus.serve_keyed(keys.model("*", op), kind, _by_name(handler), side_effect=side_effect,
                            max_bytes=max_bytes)
        bus.serve(keys.models_list(), Empty, self.list)


def _by_name(handler: Callable[[str, Any], Message]) -> Callable[[str, Any], Message]:
    """Adapt ``handler(name, request)`` to a queryable handler of ``(key, request)``."""
    return lambda key, req: handler(keys.parse_model(key).name, req)


def setup(bus: Bus) -> None:
    """run_service entry: load the store and declare every queryable."""
    ModelServer().declare(bus)
