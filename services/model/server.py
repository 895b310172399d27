"""The model server: every model of the store, one queryable per operation (``keys.model("*", op)``).

Changes to one model (set_reference, add_line, import, reset) are serialised by a per-model lock and
written to the store before the reply; predict, label_line (a dry run), info and export read the model's
current revision, an immutable value, so a predict during an add_line sees the old or the new revision.
A store file that failed to load (checksum, decoding, a non-finite or absurd value, another model's
file, not a regular file: see store) is logged, listed in ``models/list`` under ``problems`` with the
reason, left in place, and blocks its name (every request on it is refused with the reason) until it is
moved or fixed; every other model serves.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from edgetrace.services.model.online import OnlineModel
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.model.store import ModelStore, Unreadable, unwrap
from edgetrace.shared import keys
from edgetrace.shared.bus import DEFAULT_MAX_BYTES, Bus
from edgetrace.shared.errors import Conflict, EdgetraceError, MessageError, NotFound
from edgetrace.shared.keys import ModelOp
from edgetrace.shared.messages import Array, Message
from edgetrace.shared.model_messages import (
    ADD_LINE_MAX_BYTES,
    IMPORT_MAX_BYTES,
    MAX_MODEL_TAPS,
    PREDICT_BATCH_MAX_BYTES,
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
    StoreProblem,
)
from edgetrace.shared.rig_messages import Empty

log = logging.getLogger(__name__)


class ModelServer:
    """The models of one store folder, by name; each method answers one operation."""

    def __init__(self, settings: ModelSettings | None = None) -> None:
        self.settings = settings or ModelSettings.from_env()
        self.store = ModelStore(self.settings.store_dir)
        self._models: dict[str, OnlineModel] = {}
        self._unreadable: dict[str, Unreadable] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._registry = threading.Lock()
        self._load_all()

    def _load_all(self) -> None:
        for name, path in self.store.entries():
            try:
                self._models[name] = self._load(name)
            except Exception as exc:  # one bad file must never stop the others loading
                self._report(Unreadable(name, path, _reason(exc)), exc)
        log.info("loaded %d models from %s (%d unreadable)", len(self._models), self.store.folder,
                 len(self._unreadable))

    def _load(self, name: str) -> OnlineModel:
        """The model of one store file, checked: its checksum, its values, and that it is that model."""
        keys.check_name(name, "model file name")
        model = OnlineModel.from_document(self.store.load(name), self.settings, persist=self.store.save)
        if model.name != name:
            raise MessageError(f"{self.store.path(name)} holds model {model.name!r}, not {name!r} (renamed "
                               f"or copied?): rename it back, or import it under this name")
        return model

    def _report(self, bad: Unreadable, exc: Exception) -> None:
        self._unreadable[bad.name] = bad
        expected = isinstance(exc, OSError | EdgetraceError)
        log.error("model file %s could not be loaded and is left in place: %s", bad.path, bad.reason,
                  exc_info=None if expected else exc)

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
        bad = self._unreadable.get(name)
        if bad is not None:
            raise Conflict(f"store file {bad.path} of model {name!r} could not be loaded "
                           f"({bad.reason}); it was left in place: move or repair it, then restart",
                           field="name")

    def set_reference(self, name: str, req: SetReferenceRequest) -> ModelInfo:
        with self.lock(name):
            self._check_loadable(name)
            if name in self._models:
                raise Conflict(f"model {name!r} already has a reference; reset it first", field="name")
            self._check_no_stray_file(name)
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
            res = model.add_line(req.taxels.numpy(), req.positions_mm.numpy(), req.edge_mm)
        return LineReply(edge_mm=res.edge_mm, phi=res.phi, bracketed=res.bracketed, added=res.added,
                         revision=res.revision, n_taps=res.n_taps, r_mm=Array.of(res.r_mm),
                         dissimilarity=Array.of(res.dissimilarity))

    def label_line(self, name: str, req: LabelLineRequest) -> LabelsReply:
        res = self.model(name).label_line(req.taxels.numpy(), req.positions_mm.numpy(),
                                          predict_within_mm=req.predict_within_mm)
        return LabelsReply(edge_mm=res.edge_mm, bracketed=res.bracketed, revision=res.revision,
                           r_mm=Array.of(res.r_mm), dissimilarity=Array.of(res.dissimilarity),
                           predicted_r_mm=Array.of(res.predicted_r_mm))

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
        """Load a ModelDocument, or a store file (its checksum checked), as model ``name``. An existing
        model is replaced only if the request asks to, and its file is then kept as the backup."""
        with self.lock(name):
            self._check_loadable(name)
            document, _ = unwrap(req.document)
            model = OnlineModel.from_document(document, self.settings, name=name, persist=self.store.save)
            current = self._models.get(name)
            if current is not None and not req.replace:
                raise Conflict(f"model {name!r} exists at revision {current.revision} (the document is "
                               f"revision {model.revision}); import with replace to overwrite it (its "
                               f"file is then kept as {self.store.backup_path(name).name})", field="name")
            if current is None:
                self._check_no_stray_file(name)
            self.store.save(name, model.to_document(), backup=current is not None)
            self._models[name] = model
            return model.info()

    def _check_no_stray_file(self, name: str) -> None:
        """Refuse to create a model over a file that appeared after start-up (never overwrite it unread)."""
        if self.store.exists(name):
            raise Conflict(f"{self.store.path(name)} appeared after the server started and was never "
                           f"loaded; restart the server to load it, or move it away", field="name")

    def reset(self, name: str, _req: Empty) -> ResetReply:
        """Remove the model; its file is kept as the model's backup (see store)."""
        with self.lock(name):
            self._check_loadable(name)
            existed = self._models.pop(name, None) is not None
            removed = self.store.delete(name)
            return ResetReply(name=name, removed=existed or removed)

    def list(self, _req: Empty) -> ModelList:
        models = [m.info() for _, m in sorted(self._models.items())]
        problems = [StoreProblem(file=str(bad.path), error=bad.reason)
                    for _, bad in sorted(self._unreadable.items())]
        return ModelList(models=models, problems=problems)

    def declare(self, bus: Bus) -> None:
        """One queryable per operation, for every model name, plus the list. The four that change a model
        act only on an explicit request sent to one model's key; each has its payload limit."""
        ops: dict[ModelOp, tuple[type[Any], Callable[[str, Any], Message], bool, int]] = {
            ModelOp.SET_REFERENCE: (SetReferenceRequest, self.set_reference, True, DEFAULT_MAX_BYTES),
            ModelOp.ADD_LINE: (AddLineRequest, self.add_line, True, ADD_LINE_MAX_BYTES),
            ModelOp.LABEL_LINE: (LabelLineRequest, self.label_line, False, ADD_LINE_MAX_BYTES),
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


def _reason(exc: Exception) -> str:
    """Why a file failed, as one line: the error's own words (with its type when it is unexpected)."""
    if isinstance(exc, EdgetraceError | OSError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def setup(bus: Bus) -> None:
    """run_service entry: load the store and declare every queryable."""
    ModelServer().declare(bus)
