"""Typed settings of the model server, from ``EDGETRACE_MODEL_*`` (compose.yaml: store /data/models)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from shared.config import from_env

ENV_PREFIX = "EDGETRACE_MODEL_"


@dataclass(frozen=True)
class ModelSettings:
    """``store_dir``: folder of model files; ``sigma_n``: taxel noise (px) of new models, fixed per model —
    1.0 px until the simulated sensor's noise is measured (the paper's rig: 1.14); ``r_range_mm``: the
    prediction search range ±r; ``add_unbracketed``: whether a line whose dissimilarity minimum is at
    its end is still added to the model."""

    store_dir: str = "./models"
    sigma_n: float = 1.0
    r_range_mm: float = 15.0
    add_unbracketed: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_n) and self.sigma_n > 0):
            raise ValueError(f"EDGETRACE_MODEL_SIGMA_N must be a positive number (px); got {self.sigma_n}")
        if not (math.isfinite(self.r_range_mm) and 1.0 <= self.r_range_mm <= 100.0):
            raise ValueError(f"EDGETRACE_MODEL_R_RANGE_MM must be in [1, 100] mm; got {self.r_range_mm}")
        if not self.store_dir:
            raise ValueError("EDGETRACE_MODEL_STORE_DIR must name a folder")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: object) -> ModelSettings:
        return from_env(cls, ENV_PREFIX, env, **overrides)
