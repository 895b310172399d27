"""Every parameter of the contour-following policy in one typed place; the defaults are the paper's.

``PolicySettings()`` is the policy as published (Algorithms 1–4, constants of the authors' code).
``PolicySettings.improved()`` (the "improved" preset, which ``edgetrace run``/``paper`` and the coordinator
service use unless told ``--preset paper``) switches on documented departures, each its own setting:

- ``retake_unbracketed``: a line whose dissimilarity minimum falls at its end is retaken centred there;
- ``triangle_leg_mm`` 3 mm: a better bootstrap gradient (1 mm legs point 16–51° off);
- ``tolerance_sd``: the tolerance grows with the predicted r uncertainty;
- ``corrections`` 2: far over free space r is only known to be large, so Localisation may move twice;
- ``realign_start``: the sensor angle is referred to the edge direction from the first two edge points,
  so later taps meet the edge at the reference tap's angle;
- ``arc_turn_max_deg``: Exploration follows the arc through the last three edge points;
- ``contact_checks`` and ``recover_turns``: a line that does not cross the edge never reaches the model
  (it is retaken further out or in), and a step whose line touched nothing is retried turned toward the
  object (overshot corners and petal tips);
- ``contact_fraction`` 0.1: a tap counts as touching from a tenth of the way from free space to pressing
  (a quarter rejected on-edge taps on the compliant brick, whose pins move less);
- ``skip_explained``: a line whose taps the model already predicts within the tolerance is not added;
- ``grazing_fraction`` 0.45: a failed localisation on a tap that barely touches is retried turned toward
  the object before a line is collected (corners of the brick).

On the simulated rig these took the circle from 0.80 to 0.18 mm mean error at 5 mm steps and made 15 and
20 mm steps and the brick complete (REPORT.md of ``edgetrace paper``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from shared.config import from_env
from shared.errors import ConfigError

ENV_PREFIX = "EDGETRACE_POLICY_"
PRESETS = ("paper", "improved")
DEFAULT_PRESET = "improved"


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
    tolerance_sd: float = 0.0
    """If > 0, tolerance = max(tolerance_mm, tolerance_sd × predicted r SD); 0 is the paper's fixed rule."""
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
    """Bootstrap triangle leg length (the authors' code: 1 mm; 3 mm is more robust)."""
    start_theta_rad: float = 0.0
    """Sensor angle of the reference tap; later taps turn with the exploration direction relative to it."""
    turn_sensor: bool = True
    """Algorithm 2: rotate the sensor to stay aligned with the exploration line."""
    arc_turn_max_deg: float = 0.0
    """If > 0, Exploration follows the arc through the last three edge points instead of the straight line
    through the last two: the step turns as the last one did, at most this much (0 = the paper's line)."""
    realign_start: bool = False
    """Take the start's edge direction from the first two edge points rather than from the bootstrap
    gradient, so later taps meet the edge at the reference tap's angle (False = the paper)."""
    retake_unbracketed: int = 0
    """Retake a line centred on its end when the dissimilarity minimum falls there, up to this many times."""
    contact_checks: bool = False
    """Give the model only lines that cross the edge — some taps touching the object, some not — (a line
    over free space would teach it that free space is an edge), and never accept a localisation tap that
    touched nothing (False = the paper)."""
    recover_turns: int = 0
    """If a line finds no contact at all (the step overshot a corner), retry this many times from the last
    edge point, turned toward the object by ``recover_turn_deg`` more each time, half a step (0 = paper)."""
    recover_turn_deg: float = 45.0
    contact_fraction: float = 0.25
    """With contact checks, a tap touches the object when its pin movement exceeds the bootstrap line's
    least by this fraction of the line's range (free space to pressing)."""
    grazing_fraction: float = 0.0
    """With contact checks and turn recovery, a failed localisation (|r| above the tolerance) whose last
    tap's pin movement is below this fraction of the way from free space to the reference tap's (taken on
    the edge) only grazes the object — the step overshot a corner — and is retried turned toward the
    object before any line is collected (0 = off, the paper)."""
    skip_explained: bool = False
    """Before a line is added, the model predicts its taps; if every tap within ±half the line width of
    the line's edge is predicted within the tolerance of its label, the model already explains the line:
    its edge is used and it is not added (data efficiency; False = the paper, which adds every line)."""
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
        if not (math.isfinite(self.arc_turn_max_deg) and 0 <= self.arc_turn_max_deg <= 90):
            raise ValueError(f"arc_turn_max_deg must be in [0, 90]; got {self.arc_turn_max_deg} instead")
        if self.recover_turns < 0 or not (0 < self.recover_turn_deg <= 90):
            raise ValueError(f"recover_turns must be >= 0 and recover_turn_deg in (0, 90]; got "
                             f"{self.recover_turns}, {self.recover_turn_deg} instead")
        if not (0 <= self.grazing_fraction < 1):
            raise ValueError(f"grazing_fraction must be in [0, 1); got {self.grazing_fraction} instead")
        if not (0 < self.contact_fraction < 1):
            raise ValueError(f"contact_fraction must be in (0, 1); got {self.contact_fraction} instead")
        if self.retake_unbracketed < 0:
            raise ValueError(f"retake_unbracketed must be >= 0; got {self.retake_unbracketed} instead")
        if not (math.isfinite(self.tolerance_sd) and self.tolerance_sd >= 0):
            raise ValueError(f"tolerance_sd must be >= 0; got {self.tolerance_sd} instead")
        if self.tap_depth_mm is not None and not (0 < self.tap_depth_mm <= 10):
            raise ValueError(f"tap_depth_mm must be in (0, 10] mm or None; got {self.tap_depth_mm} instead")
        if len(self.triangle_offset_mm) != 2 or not all(math.isfinite(v) for v in self.triangle_offset_mm):
            raise ValueError(f"triangle_offset_mm must be two finite numbers; got {self.triangle_offset_mm!r}"
                             " instead")
        if not math.isfinite(self.start_theta_rad):
            raise ValueError(f"start_theta_rad must be finite; got {self.start_theta_rad!r}")

    @property
    def tap_spacing_mm(self) -> float:
        return 2 * self.line_half_width_mm / (self.taps_per_line - 1)

    @classmethod
    def improved(cls, **overrides: Any) -> PolicySettings:
        """The paper's policy plus the departures that made it complete where it failed (paper-targets.md)."""
        base: dict[str, Any] = {"retake_unbracketed": 2, "triangle_leg_mm": 3.0, "tolerance_sd": 2.0,
                                "recover_turns": 2, "corrections": 2, "realign_start": True,
                                "contact_checks": True, "arc_turn_max_deg": 30.0,
                                "contact_fraction": 0.1, "skip_explained": True,
                                "grazing_fraction": 0.45}
        return cls(**{**base, **overrides})

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> PolicySettings:
        """``"paper"`` (the published policy) or ``"improved"``."""
        if name not in PRESETS:
            raise ConfigError(f"preset must be one of {list(PRESETS)}; got {name!r} instead")
        try:
            return cls.improved(**overrides) if name == "improved" else cls(**overrides)
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc)) from exc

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
