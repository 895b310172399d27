"""Typed settings of the model server, from ``EDGETRACE_MODEL_*`` (compose.yaml: store /data/models)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from edgetrace.shared.config import from_env

ENV_PREFIX = "EDGETRACE_MODEL_"
# The simulated TacTip's taxel noise: the standard deviation of each taxel (dx, dy in camera px) over 40
# repeated taps at one pose with the sim's default noise (edgetrace.sim.rig.SimSettings), averaged over the
# 254 taxels of its 127-pin tip — measured by the sim helper (tests/sim:
# test_measured_taxel_scatter_is_about_one_pixel checks it).
# The paper fixed σn = 1.14 px for its real rig the same way; set EDGETRACE_MODEL_SIGMA_N for a real sensor.
SIM_TAXEL_SCATTER_PX = 1.03


@dataclass(frozen=True)
class ModelSettings:
    """``store_dir``: folder of model files; ``sigma_n``: taxel noise (px) of new models, fixed per model
    (default SIM_TAXEL_SCATTER_PX); ``r_range_mm``: the prediction search range ±r; ``add_unbracketed``:
    whether a line whose dissimilarity minimum is at its end is still added to the model."""

    store_dir: str = "./models"
    sigma_n: float = SIM_TAXEL_SCATTER_PX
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
