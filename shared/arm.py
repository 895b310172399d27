"""The arm interface every rig backend implements (the ABB IRB120 in services/arm, the simulated rig in
sim/): planar work-frame poses, taps pressed to a depth fixed in the work frame, and a stop latch.
One file per backend; ``shared.arm_server`` serves any of them on the rig's arm keys."""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

from shared.errors import SafetyError
from shared.rig_messages import Pose

OnPress = Callable[[Pose], int]
"""Called by a tap once the arm is above the pose and about to press; returns the tap's id."""


@dataclass(frozen=True)
class Tapped:
    """What a tap reached: the pose, and how many camera frames the backend published (0 if none)."""

    pose: Pose
    frames: int = 0


class StopLatch:
    """Set by a stop request, cleared only by a clear request; while set no motion is sent."""

    def __init__(self) -> None:
        self._stopped = threading.Event()
        self._reason = ""

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    def stop(self, reason: str = "") -> None:
        self._reason = reason
        self._stopped.set()

    def clear(self) -> None:
        self._stopped.clear()
        self._reason = ""

    def check(self) -> None:
        """Raise SafetyError (field "stopped") while a stop is in force."""
        if self._stopped.is_set():
            why = f" ({self._reason})" if self._reason else ""
            raise SafetyError(f"a stop is in force{why}; send arm/clear before moving again", field="stopped")


class Arm(ABC):
    """connect / disconnect, pose, move, tap; stop halts further motion until clear."""

    def __init__(self) -> None:
        self.latch = StopLatch()

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def disconnect(self) -> None: ...

    @abstractmethod
    def pose(self) -> Pose:
        """The pose the arm holds now (read from the hardware)."""

    @abstractmethod
    def known_pose(self) -> Pose | None:
        """The last pose read or reached, without touching the hardware (None if never known)."""

    @abstractmethod
    def move(self, pose: Pose) -> Pose:
        """Move to ``pose`` at the approach height; return the pose reached."""

    @abstractmethod
    def tap(self, pose: Pose, depth_mm: float | None = None, *, on_press: OnPress | None = None) -> Tapped:
        """Move above ``pose``, call ``on_press`` with the pose reached (it returns the tap id), press
        ``depth_mm`` (None = the backend's setting) and come back."""

    @property
    def stopped(self) -> bool:
        return self.latch.stopped

    def stop(self, reason: str = "") -> None:
        """Refuse every further motion until ``clear`` (a press in progress still retracts)."""
        self.latch.stop(reason)

    def clear(self) -> None:
        self.latch.clear()
