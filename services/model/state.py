"""One model revision as an immutable value, and its conversion to and from the versioned ModelDocument."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgetrace.services.model import gplvm
from edgetrace.services.model.dataset import REFERENCE_LINE, Dataset
from edgetrace.services.model.kernel import Hyper
from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import Array, check_finite, decode, encode
from edgetrace.shared.model_messages import (
    DOCUMENT_FORMAT,
    DOCUMENT_VERSION,
    LineRecord,
    ModelDocument,
    ModelInfo,
)

# a taxel noise of 1000 px is beyond any camera image; the fit bounds get a rounding margin
MAX_SIGMA_N = 1e3
_SLACK = 1e-9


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
        """Decode and check a document; ``name`` renames the model (import under another name).
        Every value must be finite and within what a fit can produce, so a damaged or crafted document
        is refused (MessageError) instead of loading with changed predictions or failing later."""
        doc = decode(document, ModelDocument)
        try:
            _check_values(doc)
            hyper = None if doc.log_sigma_f is None or doc.log_l_r is None else Hyper(
                doc.log_sigma_f, doc.log_l_r, doc.log_l_phi)
            line = doc.line.numpy().astype(np.int64)
            phi = gplvm.tap_phi(line, np.array([rec.phi for rec in doc.lines], dtype=np.float64))
            x = np.column_stack([doc.r_mm.numpy().astype(np.float64), phi])
            data = Dataset(x, np.array(doc.taxels.numpy(), dtype=np.float64), line)
        except ValueError as exc:
            raise MessageError(f"invalid ModelDocument: {exc}") from exc
        return cls(name or doc.name, doc.sigma_n, data, hyper, tuple(doc.lines), doc.revision,
                   doc.created_s, doc.updated_s)


def _check_values(doc: ModelDocument) -> None:
    """What ModelDocument's own checks leave open: whole line ids, finite line records and times, and
    θ, φ and σn within the bounds the fit works in (ValueError naming the field)."""
    line = doc.line.numpy()
    if not np.array_equal(line, np.round(line)):
        raise ValueError("line must hold whole line ids")
    check_finite(created_s=doc.created_s, updated_s=doc.updated_s)
    for i, rec in enumerate(doc.lines):
        check_finite(**{f"lines[{i}].phi": rec.phi, f"lines[{i}].edge_mm": rec.edge_mm,
                        f"lines[{i}].added_s": rec.added_s})
        if abs(rec.phi) > gplvm.PHI_BOUND or rec.taps < 1:
            raise ValueError(f"lines[{i}] must have |phi| <= {gplvm.PHI_BOUND} and taps >= 1; "
                             f"got phi {rec.phi}, taps {rec.taps}")
    if not doc.sigma_n <= MAX_SIGMA_N:
        raise ValueError(f"sigma_n must be at most {MAX_SIGMA_N} px; got {doc.sigma_n}")
    for field, value, (lo, hi) in (("log_sigma_f", doc.log_sigma_f, gplvm.LOG_SIGMA_F_BOUNDS),
                                   ("log_l_r", doc.log_l_r, gplvm.LOG_L_R_BOUNDS)):
        if value is not None and not lo - _SLACK <= value <= hi + _SLACK:
            raise ValueError(f"{field} must lie in [{lo:.4g}, {hi:.4g}] (the fit's bounds); got {value}")
