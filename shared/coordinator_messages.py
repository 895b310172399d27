"""Messages of the coordinator service: start a run on a rig, its progress, and its state.

A run's record comes back in its reply when asked (``RunRequest.return_files``): the run's files are
small (a few hundred kB), the reply arrives exactly when they are complete, and the caller needs no
access to the service's disk or a second key (the record stays under the service's results root too).
"""

from __future__ import annotations

import math
from pathlib import PurePosixPath
from typing import Any, Literal

import msgspec

from edgetrace.shared.errors import InvalidName
from edgetrace.shared.keys import check_name
from edgetrace.shared.messages import Message

RECORD_FILES = ("run.json", "taps.npz", "metrics.json", "run.png")
"""The files of a run record, as ``RunReply.files`` carries them."""


class RunRequest(Message):
    """Trace one contour. ``stimulus`` (a built-in name) or ``stimulus_json`` (a user outline) is loaded
    into the simulator first; leave both empty on a real rig. ``settings`` overrides PolicySettings fields
    on top of ``preset`` ("paper": the policy as published; "improved": with the documented departures).

    ``model``: the model to train (default ``{rig}-{stimulus}``, ``{rig}-run`` with no stimulus). A model
    that exists is refused unless ``fresh`` (then it alone is reset first). ``out_dir``: a relative folder
    under the service's results root (default: the run id); ``..`` and absolute paths are refused.
    ``return_files``: put the record's files in the reply."""

    stimulus: str | None = None
    stimulus_json: str | None = None
    seed: int = 0
    preset: Literal["paper", "improved"] = "improved"
    settings: dict[str, Any] = msgspec.field(default_factory=dict)
    model: str | None = None
    fresh: bool = False
    out_dir: str | None = None
    return_files: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stimulus is not None and self.stimulus_json is not None:
            raise ValueError("give stimulus or stimulus_json, not both")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0; got {self.seed} instead")
        if self.model is not None:
            try:
                check_name(self.model, "model")
            except InvalidName as exc:
                raise ValueError(str(exc)) from None
        if self.out_dir is not None:
            check_relative(self.out_dir, "out_dir")


def check_relative(path: str, what: str) -> str:
    """``path`` if it is a relative path that stays below its root (no ``..``, not absolute), else
    ValueError naming ``what``."""
    parts = PurePosixPath(path).parts
    if not path or path.startswith(("/", "\\")) or ":" in path[:2] or not parts or ".." in parts \
            or "\\" in path or "\x00" in path:
        raise ValueError(f"{what} must be a relative folder below the results root, without '..'; "
                         f"got {path!r} instead")
    return path


class RunReply(Message):
    """How a run ended, its metrics (the error figures only with a ground truth), the model it trained,
    where its record is on the service's host, and (if asked) the record's files by name."""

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
    model: str = ""
    tracked: bool | None = None
    files: dict[str, bytes] = msgspec.field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("mean_error_mm", "sd_error_mm"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be finite or absent; got {value}")
        unknown = sorted(set(self.files) - set(RECORD_FILES))
        if unknown:
            raise ValueError(f"files must be among {list(RECORD_FILES)}; got {unknown}")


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
