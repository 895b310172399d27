"""One model revision as an immutable value, and its conversion to and from the versioned ModelDocument."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.model import gplvm
from services.model.dataset import REFERENCE_LINE, Dataset
from services.model.kernel import Hyper
from shared.errors import MessageError
from shared.messages import Array, decode, encode
from shared.model_messages import DOCUMENT_FORMAT, DOCUMENT_VERSION, LineRecord, ModelDocument, ModelInfo


@dataclass(frozen=True)
class ModelState:
    """The reference tap (row 0 of ``data``), every labelled line, θ (None before the first line), σn."""

    name: str
    sigma_n: float
    data: Dataset
    hyper: Hyper | None
    lines: tuple[LineRecord, ...]
    revision: int
    created_s: float
    updated_s: float

    @classmethod
    def new(cls, name: str, reference: np.ndarray, sigma_n: float, now: float) -> ModelState:
        line = np.array([REFERENCE_LINE], dtype=np.int64)
        data = Dataset(np.zeros((1, 2)), reference[None, :].copy(), line)
        return cls(name, sigma_n, data, None, (), 1, now, now)

    @property
    def reference(self) -> np.ndarray:
        return self.data.y[0]

    @property
    def line_phi(self) -> np.ndarray:
        return np.array([line.phi for line in self.lines], dtype=np.float64)

    def info(self) -> ModelInfo:
        h = self.hyper
        return ModelInfo(
            name=self.name, n_taps=self.data.n, n_lines=len(self.lines),
            sigma_f=h.sigma_f if h else None, l_r_mm=h.l_r if h else None,
            l_phi=h.l_phi if h else 1.0, sigma_n=self.sigma_n, revision=self.revision,
            created_s=self.created_s, updated_s=self.updated_s, lines=list(self.lines),
        )

    def to_document(self) -> bytes:
        h = self.hyper
        doc = ModelDocument(
            format=DOCUMENT_FORMAT, doc_version=DOCUMENT_VERSION, name=self.name, sigma_n=self.sigma_n,
            revision=self.revision, created_s=self.created_s, updated_s=self.updated_s,
            taxels=Array.of(self.data.y), r_mm=Array.of(self.data.x[:, 0]),
            line=Array.of(self.data.line.astype(np.int64)), lines=list(self.lines),
            log_sigma_f=h.log_sigma_f if h else None, log_l_r=h.log_l_r if h else None,
            log_l_phi=h.log_l_phi if h else gplvm.FIXED_LOG_L_PHI,
        )
        return encode(doc)

    @classmethod
    def from_document(cls, document: bytes, name: str | None = None) -> ModelState:
        """Decode and check a document; ``name`` renames the model (import under another name)."""
        doc = decode(document, ModelDocument)
        try:
            hyper = None if doc.log_sigma_f is None or doc.log_l_r is None else Hyper(
                doc.log_sigma_f, doc.log_l_r, doc.log_l_phi)
        except ValueError as exc:
            raise MessageError(f"invalid ModelDocument: {exc}") from exc
        line = doc.line.numpy().astype(np.int64)
        phi = gplvm.tap_phi(line, np.array([rec.phi for rec in doc.lines], dtype=np.float64))
        x = np.column_stack([doc.r_mm.numpy().astype(np.float64), phi])
        data = Dataset(x, np.array(doc.taxels.numpy(), dtype=np.float64), line)
        return cls(name or doc.name, doc.sigma_n, data, hyper, tuple(doc.lines), doc.revision,
                   doc.created_s, doc.updated_s)
