"""The parameters of the paper's policy (Algorithms 1–4) in one typed place; the defaults are the
constants of the authors' code. Departures from the paper are rules (``rules.py``), combined with these
settings into a policy by ``presets.py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from edgetrace.shared.config import from_env
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.limits import TAP_DEPTH_TEXT, is_tap_depth

ENV_PREFIX = "EDGETRACE_POLICY_"


@dataclass(frozen=True)
class PolicySettings:
    """Contour-following parameters (lengths in mm, angles in rad)."""

    step_mm: float = 5.0
    """Exploration step length."""
    taps_per_line: int = 21
    """Taps in one data-collection line (21, 11, 6 in the paper: 1, 2, 4 mm spacing over ±10 mm)."""
    line_half_width_mm: float = 10.0
    """A data-collection line spans ±this about its centre, perpendicular to the exploration line."""
    tolerance_mm: float = 2.0
    """Localisation: a second prediction |r| above this means the model is wrong here; collect a line."""
    corrections: int = 1
    """Localisation moves by the predicted r and taps again this many times while |r| exceeds the tolerance
    before the model counts as wrong (the paper: once). Far over free space r is only known to be large."""
    tap_depth_mm: float | None = None
    """Tap depth passed to the rig (None = the rig's own setting, 5 mm on the paper's rig)."""
    max_steps: int = 300
    """Stop after this many exploration steps (the authors' code used 300) and record why."""
    max_taps: int = 5000
    """Stop after this many taps in total, whatever happens, and record why."""
    max_lines: int = 30
    """Stop once this many lines were collected: a model that keeps failing has lost the edge (the paper's
    worst case needed 5)."""
    max_move_mm: float = 15.0
    """A predicted displacement is clipped to ±this before the corrective move (the authors' code: 15 mm)."""
    triangle_offset_mm: tuple[float, float] = (-3.0, 0.0)
    """Bootstrap triangle: its right-angle corner relative to the start (the authors' code: (−3, 0))."""
    triangle_leg_mm: float = 1.0
    """Bootstrap triangle leg length (the authors' code: 1 mm)."""
    start_theta_rad: float = 0.0
    """Sensor angle of the reference tap; later taps turn with the exploration direction relative to it."""
    turn_sensor: bool = True
    """Algorithm 2: rotate the sensor to stay aligned with the exploration line."""
    max_sensor_turn_deg: float = 85.0
    """The sensor turns at most this much from one move to the next (below the arm's per-move limit, 90°
    by default); it catches up with the exploration direction over the following steps."""
    refine_edge: bool = True
    """Edge estimate after Localisation = second tap − its predicted r (False: the second tap itself)."""
    leave_start_steps: float = 2.0
    """The loop counts as gone round only after the trace has been this many steps from the start."""

    def __post_init__(self) -> None:
        positive = {
            "step_mm": self.step_mm, "line_half_width_mm": self.line_half_width_mm,
            "tolerance_mm": self.tolerance_mm, "max_move_mm": self.max_move_mm,
            "triangle_leg_mm": self.triangle_leg_mm, "leave_start_steps": self.leave_start_steps,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number; got {value!r} instead")
        if self.corrections < 1:
            raise ValueError(f"corrections must be >= 1; got {self.corrections} instead")
        if self.taps_per_line < 3:
            raise ValueError(f"taps_per_line must be at least 3; got {self.taps_per_line} instead")
        if self.max_steps < 1 or self.max_taps < 1 or self.max_lines < 1:
            raise ValueError("max_steps, max_taps and max_lines must be >= 1; got "
                             f"{self.max_steps}, {self.max_taps}, {self.max_lines}")
        if self.tap_depth_mm is not None and not is_tap_depth(self.tap_depth_mm):
            raise ValueError(f"tap_depth_mm must be {TAP_DEPTH_TEXT} or None; got {self.tap_depth_mm}")
        if not 0 < self.max_sensor_turn_deg <= 180:
            raise ValueError(f"max_sensor_turn_deg must be in (0, 180]; got {self.max_sensor_turn_deg}")
        if len(self.triangle_offset_mm) != 2 or not all(math.isfinite(v) for v in self.triangle_offset_mm):
            raise ValueError(f"triangle_offset_mm must be two finite numbers; got {self.triangle_offset_mm!r}"
                             " instead")
        if not math.isfinite(self.start_theta_rad):
            raise ValueError(f"start_theta_rad must be finite; got {self.start_theta_rad!r}")

    @property
    def tap_spacing_mm(self) -> float:
        return 2 * self.line_half_width_mm / (self.taps_per_line - 1)

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **overrides: Any) -> PolicySettings:
        return from_env(cls, ENV_PREFIX, env, **overrides)

    def replace(self, **changes: Any) -> PolicySettings:
        try:
            return dataclasses.replace(self, **changes)
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc)) from exc

    def as_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PolicySettings:
        """Rebuild from ``as_dict`` output (a saved run record); unknown names are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ConfigError(f"unknown policy settings {unknown}; known: {sorted(names)}")
        fixed = dict(values)
        if "triangle_offset_mm" in fixed:
            fixed["triangle_offset_mm"] = tuple(float(v) for v in fixed["triangle_offset_mm"])
        try:
            return cls(**fixed)
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc)) from exc


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
