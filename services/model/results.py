"""What the model's operations return: the same types in process (OnlineModel) and over the bus
(ModelClient)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prediction:
    r_mm: float
    phi: float
    r_sd_mm: float
    revision: int
    log_density: float = 0.0


@dataclass(frozen=True)
class LineResult:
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
    edge_mm: float
    bracketed: bool
    r_mm: np.ndarray
    predicted_r_mm: np.ndarray
    revision: int
