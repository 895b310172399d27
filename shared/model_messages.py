"""Messages of the model server (``edgetrace/@v1/model/{name}/{op}``) and its one export document.

Requests check shapes and finiteness on decode (a bad request is refused before it reaches a model);
the server checks what depends on state (a reference exists, positions increase).
"""

from __future__ import annotations

import math

import msgspec

from shared.messages import Array, Message, check_finite, finite_array
from shared.rig_messages import N_TAXELS

DOCUMENT_FORMAT = "edgetrace-gplvm"
DOCUMENT_VERSION = 1


class SetReferenceRequest(Message):
    """Create a model from its one labelled tap (r = 0, φ = 0); ``sigma_n`` overrides the default."""

    taxels: Array
    sigma_n: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.taxels, "taxels", shape=(N_TAXELS,))
        if self.sigma_n is not None and not (math.isfinite(self.sigma_n) and self.sigma_n > 0):
            raise ValueError(f"sigma_n must be a positive number; got {self.sigma_n} instead")


class AddLineRequest(Message):
    """A line of k taps (k×254) at increasing positions along the line (k, mm)."""

    taxels: Array
    positions_mm: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.taxels, "taxels", shape=(None, N_TAXELS))
        finite_array(self.positions_mm, "positions_mm", shape=(None,))


class LineReply(Message):
    """How a line was labelled: edge position along it, its φ, whether the line bracketed the edge and
    was added, and the model revision after the request."""

    edge_mm: float
    phi: float
    bracketed: bool
    added: bool
    revision: int
    n_taps: int
    r_mm: Array
    dissimilarity: Array


class PredictRequest(Message):
    taxels: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.taxels, "taxels", shape=(N_TAXELS,))


class PredictionReply(Message):
    """(r mm, φ) of a tap at the maximum of its predictive density, the r uncertainty, the revision used."""

    r_mm: float
    phi: float
    r_sd_mm: float
    revision: int
    log_density: float


class PredictBatchRequest(Message):
    taxels: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.taxels, "taxels", shape=(None, N_TAXELS))


class PredictionBatchReply(Message):
    r_mm: Array
    phi: Array
    r_sd_mm: Array
    log_density: Array
    revision: int


class LineRecord(msgspec.Struct, forbid_unknown_fields=True):
    """One line in a model: its φ, the edge position found along it, and when it was added."""

    phi: float
    edge_mm: float
    bracketed: bool
    taps: int
    added_s: float


class ModelInfo(Message):
    """A model's size, hyperparameters (None before the first line), σn, revision and timestamps."""

    name: str
    n_taps: int
    n_lines: int
    sigma_f: float | None
    l_r_mm: float | None
    l_phi: float
    sigma_n: float
    revision: int
    created_s: float
    updated_s: float
    lines: list[LineRecord] = msgspec.field(default_factory=list)


class ExportReply(Message):
    """A model as one ModelDocument (msgpack bytes)."""

    document: bytes


class ImportRequest(Message):
    """Load a ModelDocument under the requested name; ``replace`` allows overwriting an existing model."""

    document: bytes
    replace: bool = False


class ResetReply(Message):
    name: str
    removed: bool


class StoreProblem(msgspec.Struct, forbid_unknown_fields=True):
    """A store file that could not be loaded (left in place)."""

    file: str
    error: str


class ModelList(Message):
    models: list[ModelInfo]
    problems: list[StoreProblem] = msgspec.field(default_factory=list)


class ModelDocument(Message):
    """A whole model, versioned: what the store writes and export/import carry.

    Row 0 of ``taxels`` is the reference tap; ``line`` gives each tap's line (−1 for the reference);
    φ of a tap is its line's ``phi``. Hyperparameters are natural logs (None before the first line).
    """

    format: str
    doc_version: int
    name: str
    sigma_n: float
    revision: int
    created_s: float
    updated_s: float
    taxels: Array
    r_mm: Array
    line: Array
    lines: list[LineRecord]
    log_sigma_f: float | None
    log_l_r: float | None
    log_l_phi: float

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.format != DOCUMENT_FORMAT or self.doc_version != DOCUMENT_VERSION:
            raise ValueError(
                f"document must be {DOCUMENT_FORMAT} version {DOCUMENT_VERSION}; "
                f"got {self.format!r} version {self.doc_version} instead"
            )
        check_finite(sigma_n=self.sigma_n, log_l_phi=self.log_l_phi)
        y = finite_array(self.taxels, "taxels", shape=(None, N_TAXELS))
        n = y.shape[0]
        finite_array(self.r_mm, "r_mm", shape=(n,))
        line = finite_array(self.line, "line", shape=(n,))
        if n == 0 or line[0] != -1 or self.r_mm.numpy()[0] != 0.0:
            raise ValueError("row 0 must be the reference tap (line −1, r = 0)")
        if line.size and (line.min() < -1 or line.max() >= len(self.lines)):
            raise ValueError(f"line ids must lie in −1…{len(self.lines) - 1}")
        if (self.log_sigma_f is None) != (self.log_l_r is None) or (self.lines and self.log_sigma_f is None):
            raise ValueError("log_sigma_f and log_l_r must both be set once the model has lines")
        if self.sigma_n <= 0 or self.revision < 1:
            raise ValueError(f"sigma_n must be > 0 and revision ≥ 1; got {self.sigma_n}, {self.revision}")
