"""Messages of the model server (``edgetrace/@v1/model/{name}/{op}``) and its one export document.

Requests check shapes and finiteness on decode (a bad request is refused before it reaches a model);
the server checks what depends on state (a reference exists, positions increase, taps have the taxel count
of the model's reference tap). Taxels are [dx, dy] of every pin, so D = 2 × pins: any even count (254 for
the 127-pin TacTip); a model is built for its reference tap's count and refuses taps of another.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np

from edgetrace.shared.messages import Array, Message, check_finite, finite_array

DOCUMENT_FORMAT = "edgetrace-gplvm"
DOCUMENT_VERSION = 1

# Bounds on what one request may carry, checked on the array shapes at decode (the bus checks the payload
# length against the byte limits below first, before decoding). A line of the policy has 6-21 taps;
# offline evaluation predicts 147 taps at once; the largest model of `make paper` held 505 taps.
MAX_LINE_TAPS = 200
"""Taps in one add_line (25,800 drove the server out of memory: the fit is cubic in the taps)."""
MAX_BATCH_TAPS = 1024
"""Taps in one predict_batch."""
MAX_MODEL_TAPS = 2048
"""Taps in one model (reference included): add_line beyond it is refused, a document above it is invalid."""
MAX_TAXELS = 1024
"""Taxels per tap (2 × pins): room for 512 pins (the 127-pin tip has 254, a 331-pin tip 662)."""
_WIRE_SLACK = 4096
ADD_LINE_MAX_BYTES = MAX_LINE_TAPS * (MAX_TAXELS + 1) * 8 + _WIRE_SLACK
"""add_line and label_line payload limit (1.6 MiB): MAX_LINE_TAPS rows of float64 taxels and positions,
plus framing."""
PREDICT_BATCH_MAX_BYTES = MAX_BATCH_TAPS * MAX_TAXELS * 8 + _WIRE_SLACK
"""predict_batch payload limit (8.0 MiB): MAX_BATCH_TAPS rows of float64 taxels, plus framing."""
IMPORT_MAX_BYTES = MAX_MODEL_TAPS * ((MAX_TAXELS + 2) * 8 + 96) + _WIRE_SLACK
"""import payload limit (16.2 MiB): a document of MAX_MODEL_TAPS taps (taxels, r, line id) and as many
line records (under 96 bytes each), plus framing."""


def _taxel_array(arr: Array, name: str, *, rows: bool, max_rows: int | None = None) -> np.ndarray:
    """``arr`` checked as finite taxels: one tap (D) or k ≤ ``max_rows`` taps (k×D), D even and ≥ 2
    (dx, dy per pin)."""
    values = finite_array(arr, name, shape=(None, None) if rows else (None,), max_rows=max_rows)
    width = values.shape[-1]
    if width > MAX_TAXELS:
        raise ValueError(f"{name} must have at most {MAX_TAXELS} values per tap ({MAX_TAXELS // 2} pins); "
                         f"got {width}")
    if width < 2 or width % 2:
        raise ValueError(f"{name} must have an even number of values per tap (dx, dy of each pin), at least "
                         f"2; got {width}")
    return values


class SetReferenceRequest(Message):
    """Create a model from its one labelled tap (r = 0, φ = 0); ``sigma_n`` overrides the default."""

    taxels: Array
    sigma_n: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _taxel_array(self.taxels, "taxels", rows=False)
        if self.sigma_n is not None and not (math.isfinite(self.sigma_n) and self.sigma_n > 0):
            raise ValueError(f"sigma_n must be a positive number; got {self.sigma_n} instead")


class AddLineRequest(Message):
    """A line of k ≤ MAX_LINE_TAPS taps (k×D) at increasing positions along the line (k, mm); the edge is
    placed by dissimilarity to the reference (the paper) unless ``edge_mm`` gives it (mm along the line,
    found by the caller, e.g. from pin energy)."""

    taxels: Array
    positions_mm: Array
    edge_mm: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _taxel_array(self.taxels, "taxels", rows=True, max_rows=MAX_LINE_TAPS)
        finite_array(self.positions_mm, "positions_mm", shape=(None,), max_rows=MAX_LINE_TAPS)
        if self.edge_mm is not None:
            check_finite(edge_mm=self.edge_mm)


class LabelLineRequest(Message):
    """Label a line of k taps (k×D) at increasing positions (k, mm) without adding it; predict the r of
    every tap whose |label| ≤ ``predict_within_mm`` (None: predict none)."""

    taxels: Array
    positions_mm: Array
    predict_within_mm: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _taxel_array(self.taxels, "taxels", rows=True, max_rows=MAX_LINE_TAPS)
        finite_array(self.positions_mm, "positions_mm", shape=(None,), max_rows=MAX_LINE_TAPS)
        if self.predict_within_mm is not None and not (
                math.isfinite(self.predict_within_mm) and self.predict_within_mm >= 0):
            raise ValueError("predict_within_mm must be a finite distance ≥ 0 mm; "
                             f"got {self.predict_within_mm}")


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


class LabelsReply(Message):
    """How a line would be labelled (the model unchanged): edge position along it, whether the line
    brackets it, each tap's r and dissimilarity to the reference, the predicted r of the taps within the
    requested distance (NaN elsewhere), and the revision used."""

    edge_mm: float
    bracketed: bool
    revision: int
    r_mm: Array
    dissimilarity: Array
    predicted_r_mm: Array


class PredictRequest(Message):
    taxels: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        _taxel_array(self.taxels, "taxels", rows=False)


class PredictionReply(Message):
    """(r mm, φ) of a tap at the maximum of its predictive density, the r uncertainty, the revision used."""

    r_mm: float
    phi: float
    r_sd_mm: float
    revision: int
    log_density: float


class PredictBatchRequest(Message):
    """Up to MAX_BATCH_TAPS taps (k×254) predicted under one revision."""

    taxels: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        _taxel_array(self.taxels, "taxels", rows=True, max_rows=MAX_BATCH_TAPS)


class PredictionBatchReply(Message):
    r_mm: Array
    phi: Array
    r_sd_mm: Array
    log_density: Array
    revision: int


class LineRecord(msgspec.Struct):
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


class StoreProblem(msgspec.Struct):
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
        y = _taxel_array(self.taxels, "taxels", rows=True, max_rows=MAX_MODEL_TAPS)
        n = y.shape[0]
        if len(self.lines) > MAX_MODEL_TAPS:
            raise ValueError(f"lines must number at most {MAX_MODEL_TAPS}; got {len(self.lines)}")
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
