"""What the bridge checks before anything reaches the controller: a workspace box and a z floor in the
work frame, a maximum rotation per move and a cumulative one (θ unwrapped, from the work frame's 0),
speed limits, and a stop latch. A refused request raises
SafetyError naming the limit; the controller is sent nothing. (The RAPID side can add world zones,
``WZBoxDef``, that the controller enforces on its own: these checks do not replace them.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_protocol import CartesianPose
from edgetrace.shared.errors import SafetyError
from edgetrace.shared.limits import (
    MAX_ROTATION_DEG,
    MAX_TOTAL_ROTATION_DEG,
    check_rotation,
    check_total_rotation_limit,
)


@dataclass(frozen=True)
class Limits:
    """The safe envelope, in the work frame (z points down into the object: the floor is a maximum z)."""

    x_min_mm: float = -150.0
    x_max_mm: float = 50.0
    y_min_mm: float = -100.0
    y_max_mm: float = 100.0
    z_min_mm: float = -50.0
    z_floor_mm: float = 8.0
    max_rotation_deg: float = MAX_ROTATION_DEG
    max_total_rotation_deg: float = MAX_TOTAL_ROTATION_DEG
    max_tilt_deg: float = 1.0
    max_linear_speed_mm_s: float = 50.0
    max_angular_speed_deg_s: float = 90.0

    def __post_init__(self) -> None:
        for lo, hi in (("x_min_mm", "x_max_mm"), ("y_min_mm", "y_max_mm"), ("z_min_mm", "z_floor_mm")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"{lo} must be below {hi}; got {getattr(self, lo)} and {getattr(self, hi)}")
        for name in ("max_tilt_deg", "max_linear_speed_mm_s", "max_angular_speed_deg_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive; got {value} instead")
        check_total_rotation_limit(self.max_rotation_deg, self.max_total_rotation_deg)

    def check_position(self, x: float, y: float, z: float, what: str = "target",
                       prefix: str = "pose.") -> None:
        """Raise SafetyError if (x, y, z) is not finite, outside the box or below the floor. Fields name
        the request's (``pose.x_mm``, as the sim does); a target below the floor is its tap depth's fault
        (the approach height is checked with the settings)."""
        for axis, value in (("x", x), ("y", y), ("z", z)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise SafetyError(f"{what} {axis} must be a finite number; got {value!r}",
                                  field=f"{prefix}{axis}_mm")
        self._within("x", x, self.x_min_mm, self.x_max_mm, what, prefix)
        self._within("y", y, self.y_min_mm, self.y_max_mm, what, prefix)
        if z > self.z_floor_mm:
            raise SafetyError(f"{what} z = {z:g} mm is below the z floor (z_floor_mm = {self.z_floor_mm:g};"
                              " work-frame z points down)",
                              field="depth_mm" if prefix == "pose." else f"{prefix}z_mm")
        if z < self.z_min_mm:
            raise SafetyError(f"{what} z = {z:g} mm is above the workspace (z_min_mm = {self.z_min_mm:g})",
                              field=f"{prefix}z_mm")

    def check_move(self, current: CartesianPose, target: CartesianPose) -> None:
        """Raise SafetyError unless a straight move current → target stays in the box (it is convex, so
        both ends suffice), keeps the sensor upright, and turns at most max_rotation_deg."""
        self.check_position(current.x, current.y, current.z, "current pose", "current.")
        self.check_position(target.x, target.y, target.z)
        for name, cp, field in (("current pose", current, "current.tilt"), ("target", target, "pose")):
            tilt = frames.tilt_deg(cp)
            if tilt > self.max_tilt_deg:
                raise SafetyError(f"{name} tilts the sensor by {tilt:.1f}°"
                                  f" (max_tilt_deg = {self.max_tilt_deg:g}); jog the arm upright",
                                  field=field)
        turn = frames.rotation_deg(current, target)
        if turn > self.max_rotation_deg:
            raise SafetyError(f"the move turns the sensor by {turn:.1f}°, more than max_rotation_deg ="
                              f" {self.max_rotation_deg:g}", field="pose.theta_rad")

    def check_theta(self, current_rad: float, target_rad: float, *, per_move: bool = True) -> None:
        """Raise SafetyError if the unwrapped θ turns more than max_rotation_deg (unless not ``per_move``:
        the whole of an unwind) or ends beyond ±max_total_rotation_deg (the quaternions of check_move
        cannot tell turns apart)."""
        check_rotation(current_rad, target_rad,
                       max_rotation_deg=self.max_rotation_deg if per_move else math.inf,
                       max_total_rotation_deg=self.max_total_rotation_deg)

    def check_speed(self, linear_mm_s: float, angular_deg_s: float) -> None:
        if not (math.isfinite(linear_mm_s) and 0 < linear_mm_s <= self.max_linear_speed_mm_s):
            raise SafetyError(f"linear speed must be in (0, {self.max_linear_speed_mm_s:g}] mm/s"
                              f" (max_linear_speed_mm_s); got {linear_mm_s}", field="speed")
        if not (math.isfinite(angular_deg_s) and 0 < angular_deg_s <= self.max_angular_speed_deg_s):
            raise SafetyError(f"angular speed must be in (0, {self.max_angular_speed_deg_s:g}] deg/s"
                              f" (max_angular_speed_deg_s); got {angular_deg_s}", field="speed")

    def _within(self, axis: str, value: float, lo: float, hi: float, what: str, prefix: str) -> None:
        if not lo <= value <= hi:
            raise SafetyError(f"{what} {axis} = {value:g} mm is outside the workspace box"
                              f" ({axis}_min_mm = {lo:g}, {axis}_max_mm = {hi:g})",
                              field=f"{prefix}{axis}_mm")

