"""Limits every arm backend shares: the tap depth range, and the sensor rotation per move and in total.

The sensor angle θ is tracked unwrapped (a real number, never reduced modulo 2π): a closed contour turns it
by a full turn, and each turn winds axis 6 and the sensor's cable, so besides the turn per move the total
|θ| from the work frame's 0 is bounded. ``unwind_angles`` plans the whole turns back, in legs each within
the per-move limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from shared.errors import SafetyError

TAP_DEPTH_MM = (0.0, 10.0)
"""A tap presses more than 0 and at most 10 mm (open below, closed above)."""
TAP_DEPTH_TEXT = f"in ({TAP_DEPTH_MM[0]:g}, {TAP_DEPTH_MM[1]:g}] mm"

MAX_ROTATION_DEG = 90.0
"""Default largest turn of the sensor in one move (and in one leg of an unwind)."""
MAX_TOTAL_ROTATION_DEG = 270.0
"""Default largest |θ| from the work frame's 0, unwrapped."""
MAX_UNWIND_TURNS = 4
"""The most whole turns one unwind request may ask for (a bound on the legs it plans)."""


def is_tap_depth(value: float) -> bool:
    """True if ``value`` is a finite tap depth in (0, 10] mm."""
    return math.isfinite(value) and TAP_DEPTH_MM[0] < value <= TAP_DEPTH_MM[1]


def check_tap_depth(value: float, field: str = "depth_mm",
                    error: Callable[[str], Exception] = ValueError) -> float:
    """Return ``value`` if it is a tap depth in (0, 10] mm, else raise ``error`` naming ``field``."""
    if not is_tap_depth(value):
        raise error(f"{field} must be {TAP_DEPTH_TEXT}; got {value}")
    return value


def check_rotation(current_rad: float, target_rad: float, *, max_rotation_deg: float,
                   max_total_rotation_deg: float, field: str = "pose.theta_rad") -> None:
    """Raise SafetyError (naming the limit) if turning from ``current_rad`` to ``target_rad`` (both
    unwrapped) turns more than ``max_rotation_deg``, or ends beyond ±``max_total_rotation_deg``."""
    target_deg = math.degrees(target_rad)
    if abs(target_deg) > max_total_rotation_deg:
        turns = -1 if target_deg > 0 else 1
        raise SafetyError(f"θ = {target_deg:.1f}° is beyond the cumulative rotation limit"
                          f" ±{max_total_rotation_deg:g}° (max_total_rotation_deg) from the work frame's 0;"
                          f" unwind first (arm/unwind with turns={turns}), then aim at"
                          f" {target_deg + 360.0 * turns:.1f}°", field=field)
    turn_deg = abs(math.degrees(target_rad - current_rad))
    if turn_deg > max_rotation_deg:
        raise SafetyError(f"the move turns the sensor by {turn_deg:.1f}°, more than max_rotation_deg ="
                          f" {max_rotation_deg:g}", field=field)


def check_total_rotation_limit(max_rotation_deg: float, max_total_rotation_deg: float) -> None:
    """Raise ValueError unless the limits are positive and the total allows a whole turn back from
    anywhere beyond ±180° (so an unwind is always possible before the limit is reached)."""
    for name, value in (("max_rotation_deg", max_rotation_deg),
                        ("max_total_rotation_deg", max_total_rotation_deg)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive; got {value} instead")
    if max_rotation_deg > 180.0:
        raise ValueError(f"max_rotation_deg must be at most 180; got {max_rotation_deg} instead")
    if max_total_rotation_deg < 180.0:
        raise ValueError(f"max_total_rotation_deg must be at least 180 (a whole turn back must fit);"
                         f" got {max_total_rotation_deg} instead")


def check_unwind_turns(turns: int) -> int:
    """Return ``turns`` if it is a non-zero whole number of turns of at most MAX_UNWIND_TURNS."""
    if isinstance(turns, bool) or not isinstance(turns, int) or not 0 < abs(turns) <= MAX_UNWIND_TURNS:
        raise ValueError(f"turns must be a non-zero integer in [-{MAX_UNWIND_TURNS}, {MAX_UNWIND_TURNS}];"
                         f" got {turns!r}")
    return turns


def unwind_angles(current_rad: float, turns: int, max_rotation_deg: float) -> list[float]:
    """The θ at the end of each leg of turning by ``turns`` whole turns from ``current_rad``: equal legs,
    each strictly under both ``max_rotation_deg`` and 180° (so a straight move cannot take the short way
    round the other side). The last is exactly ``current_rad + 2π·turns``."""
    check_unwind_turns(turns)
    total = 2.0 * math.pi * turns
    step = math.radians(min(max_rotation_deg, 179.0))
    legs = math.floor(abs(total) / step + 1e-9) + 1  # strictly more legs than the ratio, even at a tie
    return [current_rad + total * (i + 1) / legs for i in range(legs - 1)] + [current_rad + total]
