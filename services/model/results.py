"""What the model's operations return: one type each, the same from ``OnlineModel`` (in process) and
``ModelClient`` (over zenoh), so a caller can use either. Part of the model's client API, with
services/model/client.py.

- ``Prediction``: ``predict`` / ``predict_batch`` of a tap.
- ``LineResult``: ``add_line`` / ``add_labelled_line``, how a line was labelled and whether it was added.
- ``LineLabels``: ``label_line``, how a line would be labelled (a dry run; the model is not changed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prediction:
    """(r mm, φ) of a tap, the r standard deviation (mm), the revision used, and the log density reached."""

    r_mm: float
    phi: float
    r_sd_mm: float
    revision: int
    log_density: float = 0.0


@dataclass(frozen=True)
class LineResult:
    """How a line was labelled: edge position (mm, in the line's positions), its φ (after the refit; NaN
    when not added), whether the line bracketed the edge and was added, the revision after, each tap's r
    label (mm) and dissimilarity to the reference tap."""

    edge_mm: float
    phi: float
    bracketed: bool
    added: bool
    revision: int
    n_taps: int
    r_mm: np.ndarray
    dissimilarity: np.ndarray


@dataclass(frozen=True)
class LineLabels:
    """How the model would label a line, without changing it: the edge position (mm, in the line's
    positions) from the dissimilarity to the reference tap, whether the line brackets it, each tap's r
    label (position − edge), the model's predicted r of each tap whose |label| is within the requested
    distance (NaN for the others, and for every tap while the model has no line yet), the revision used,
    and each tap's dissimilarity to the reference."""

    edge_mm: float
    bracketed: bool
    r_mm: np.ndarray
    predicted_r_mm: np.ndarray
    revision: int
    dissimilarity: np.ndarray
