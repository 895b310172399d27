"""Messages of the coordinator service: start a run on a rig, its progress, and its state."""

from __future__ import annotations

import math
from typing import Any, Literal

import msgspec

from shared.messages import Message


class RunRequest(Message):
    """Trace one contour. ``stimulus`` (a built-in name) or ``stimulus_json`` (a user outline) is loaded
    into the simulator first; leave both empty on a real rig. ``settings`` overrides PolicySettings fields
    on top of ``preset`` ("paper": the policy as published; "improved": with the documented departures)."""

    stimulus: str | None = None
    stimulus_json: str | None = None
    seed: int = 0
    preset: Literal["paper", "improved"] = "improved"
    settings: dict[str, Any] = msgspec.field(default_factory=dict)
    model: str | None = None
    out_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stimulus is not None and self.stimulus_json is not None:
            raise ValueError("give stimulus or stimulus_json, not both")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0; got {self.seed} instead")


class RunReply(Message):
    run_id: str
    completed: bool
    reason: str
    steps: int
    taps_total: int
    taps_in_model: int
    lines_added: int
    wall_s: float
    mean_error_mm: float | None = None
    sd_error_mm: float | None = None
    record_dir: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("mean_error_mm", "sd_error_mm"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be finite or absent; got {value}")


class RunProgress(Message):
    """Published on ``coordinator/progress`` after each step of a run, and once at its end."""

    run_id: str
    step: int
    taps: int
    lines_added: int
    phase: str
    x_mm: float | None = None
    y_mm: float | None = None
    done: bool = False
    reason: str = ""


class RunStatus(Message):
    running: bool
    run_id: str = ""
    step: int = 0
    taps: int = 0
    last_reason: str = ""
