"""Limits every arm backend shares: the tap depth range, and the sensor rotation per move and in total.

The sensor angle θ is tracked unwrapped (a real number, never reduced modulo 2π): a closed contour turns it
by a full turn, and each turn winds axis 6 and the sensor's cable, so besides the turn per move the total
|θ| from the work frame's 0 is bounded. ``unwind_angles`` plans the whole turns back, in legs each within
the per-move limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from edgetrace.shared.errors import SafetyError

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
    """Raise ValueError unless the limits are positive and the total is at least 180° + the turn per
    move: then a whole turn back is always possible before any move to a θ beyond ±180°
    (``turns_to_unwind``), so a trace never has to be refused at the limit."""
    for name, value in (("max_rotation_deg", max_rotation_deg),
                        ("max_total_rotation_deg", max_total_rotation_deg)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive; got {value} instead")
    if max_rotation_deg > 180.0:
        raise ValueError(f"max_rotation_deg must be at most 180; got {max_rotation_deg} instead")
    if max_total_rotation_deg < 180.0 + max_rotation_deg:
        raise ValueError(f"max_total_rotation_deg must be at least 180 + max_rotation_deg"
                         f" ({180.0 + max_rotation_deg:g}: a whole turn back must fit before the limit);"
                         f" got {max_total_rotation_deg} instead")


def turns_to_unwind(target_rad: float) -> int:
    """The whole turns to unwind (``arm/unwind`` turns) before a move to ``target_rad`` so that it lies
    within ±180°: −1 past +180°, +1 past −180°, 0 within. After the unwind the target is
    ``target_rad + 2π·turns``; with the limits above the unwind and that move are always allowed."""
    return -round(target_rad / (2.0 * math.pi))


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
