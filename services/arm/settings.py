"""Settings of the ABB bridge (env ``EDGETRACE_ARM_*``, set by compose.yaml's rig profile).

The controller host defaults to loopback (RobotStudio's virtual controller); the real IRC5 service port
is 192.168.125.1 and must be set explicitly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from edgetrace.services.arm.safety import Limits
from edgetrace.shared.config import from_env
from edgetrace.shared.limits import check_tap_depth

ENV_PREFIX = "EDGETRACE_ARM_"


@dataclass(frozen=True)
class ArmSettings:
    """Controller address, frames, speeds, tap geometry and safety limits (mm, deg, s)."""

    host: str = "127.0.0.1"
    port: int = 5000
    connect_timeout_s: float = 3.0
    reply_timeout_s: float = 2.0  # for non-moves, and added to a move's expected duration
    move_timeout_factor: float = 2.0  # a move may take this many times its expected duration
    reconnect_timeout_s: float = 10.0
    tcp: tuple[float, ...] = (0.0, 0.0, 89.1, 0.0, 0.0, 0.0)
    work_frame: tuple[float, ...] = (400.0, 0.0, 300.0, 180.0, 0.0, 180.0)
    move_speed_mm_s: float = 25.0
    tap_speed_mm_s: float = 20.0
    angular_speed_deg_s: float = 30.0
    approach_z_mm: float = 0.0  # work-frame z between taps; a tap presses to approach_z_mm + depth
    tap_depth_mm: float = 5.0
    unwind_lift_mm: float = 10.0  # an unwind turns the sensor this far above the approach height
    limits: Limits = field(default_factory=Limits)
    """The safety envelope; its fields share this prefix (``EDGETRACE_ARM_X_MAX_MM`` …)."""

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError(f"{ENV_PREFIX}HOST must name the controller; got an empty string")
        if not 0 < self.port < 65536:
            raise ValueError(f"{ENV_PREFIX}PORT must be in 1..65535; got {self.port} instead")
        for name in ("tcp", "work_frame"):
            value = getattr(self, name)
            if len(value) != 6 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{ENV_PREFIX}{name.upper()} must be six finite numbers x,y,z,rx,ry,rz;"
                                 f" got {value} instead")
        check_tap_depth(self.tap_depth_mm, f"{ENV_PREFIX}TAP_DEPTH_MM")
        for name in ("connect_timeout_s", "reply_timeout_s", "reconnect_timeout_s", "unwind_lift_mm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{ENV_PREFIX}{name.upper()} must be positive;"
                                 f" got {getattr(self, name)} instead")
        if not (math.isfinite(self.move_timeout_factor) and self.move_timeout_factor >= 1.0):
            raise ValueError(f"{ENV_PREFIX}MOVE_TIMEOUT_FACTOR must be ≥ 1;"
                             f" got {self.move_timeout_factor} instead")
        limits = self.limits
        for name in ("move_speed_mm_s", "tap_speed_mm_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= limits.max_linear_speed_mm_s):
                raise ValueError(f"{ENV_PREFIX}{name.upper()} must be in"
                                 f" (0, {limits.max_linear_speed_mm_s:g}]"
                                 f" ({ENV_PREFIX}MAX_LINEAR_SPEED_MM_S); got {value} instead")
        if not (math.isfinite(self.angular_speed_deg_s)
                and 0 < self.angular_speed_deg_s <= limits.max_angular_speed_deg_s):
            raise ValueError(f"{ENV_PREFIX}ANGULAR_SPEED_DEG_S must be in"
                             f" (0, {limits.max_angular_speed_deg_s:g}];"
                             f" got {self.angular_speed_deg_s} instead")
        bottom = self.approach_z_mm + self.tap_depth_mm
        if not limits.z_min_mm <= self.approach_z_mm < bottom <= limits.z_floor_mm:
            raise ValueError(f"{ENV_PREFIX}APPROACH_Z_MM + TAP_DEPTH_MM must stay within z_min_mm..z_floor_mm"
                             f" ({limits.z_min_mm:g}..{limits.z_floor_mm:g}); got {self.approach_z_mm:g}"
                             f" + {self.tap_depth_mm:g}")
        if self.approach_z_mm - self.unwind_lift_mm < limits.z_min_mm:
            raise ValueError(f"{ENV_PREFIX}APPROACH_Z_MM - UNWIND_LIFT_MM must not rise above z_min_mm"
                             f" ({limits.z_min_mm:g}; z points down); got {self.approach_z_mm:g}"
                             f" - {self.unwind_lift_mm:g}")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> ArmSettings:
        """Settings and limits from one prefix; ``overrides`` may name fields of either."""
        limit_names = {f.name for f in dataclasses.fields(Limits)}
        limits = from_env(Limits, ENV_PREFIX, env, **{k: v for k, v in overrides.items() if k in limit_names})
        rest = {k: v for k, v in overrides.items() if k not in limit_names}
        return from_env(cls, ENV_PREFIX, env, limits=limits, **rest)
