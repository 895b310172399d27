"""The arm interface the bridge serves: planar work-frame poses, taps pressed at the rig's fixed height,
and a stop latch. One file per backend (``abb_arm.py``); use an arm as a context manager."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Self

from services.arm.safety import StopLatch
from shared.rig_messages import Pose

OnPress = Callable[[Pose], None]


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
    def tap(self, pose: Pose, depth_mm: float | None = None, *, on_press: OnPress | None = None) -> Pose:
        """Move above ``pose``, call ``on_press`` with the pose reached, press ``depth_mm`` and come back;
        return the pose reached."""

    @property
    def stopped(self) -> bool:
        return self.latch.stopped

    def stop(self, reason: str = "") -> None:
        """Refuse every further motion until ``clear`` (a press in progress still retracts)."""
        self.latch.stop(reason)

    def clear(self) -> None:
        self.latch.clear()
