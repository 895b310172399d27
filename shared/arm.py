"""The arm interface every rig backend implements (the ABB IRB120 in services/arm, the simulated rig in
sim/): planar work-frame poses with θ unwrapped, taps pressed to a depth fixed in the work frame, whole-turn
unwinds, and a latch that holds every motion after a stop or a hardware error until it is cleared.
One file per backend; ``edgetrace.shared.arm_server`` serves any of them on the rig's arm keys."""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Self

from edgetrace.shared.errors import EdgetraceError, HardwareError, SafetyError
from edgetrace.shared.rig_messages import Pose

OnPress = Callable[[Pose], int]
"""Called by a tap once the arm is above the pose and about to press; returns the tap's id."""


@dataclass(frozen=True)
class Tapped:
    """What a tap reached: the pose, and how many camera frames the backend published (0 if none)."""

    pose: Pose
    frames: int = 0


class StopLatch:
    """Set by a stop request or a hardware fault, cleared only by a clear request; while set no motion
    is sent. A fault (a failed leg, a lost socket mid-move, a sim failure) leaves the rig in a state a
    person should look at, so it holds like a stop."""

    def __init__(self) -> None:
        self._stopped = threading.Event()
        self._reason = ""
        self._fault = ""

    @property
    def stopped(self) -> bool:
        """True while motion is held, by a stop or a fault."""
        return self._stopped.is_set()

    @property
    def fault(self) -> str:
        """The latched hardware error ("" if none)."""
        return self._fault

    def stop(self, reason: str = "") -> None:
        self._reason = reason
        self._stopped.set()

    def latch_fault(self, message: str) -> None:
        """Hold every motion after a hardware error, until clear."""
        self._fault = message or "hardware error"
        self._stopped.set()

    def clear(self) -> None:
        self._stopped.clear()
        self._reason = ""
        self._fault = ""

    def check(self) -> None:
        """Raise SafetyError while motion is held: field "fault" for a latched hardware error, "stopped"
        for a stop."""
        if not self._stopped.is_set():
            return
        if self._fault:
            raise SafetyError(f"a hardware error is latched ({self._fault}); check the rig, then send"
                              " arm/clear before moving again", field="fault")
        why = f" ({self._reason})" if self._reason else ""
        raise SafetyError(f"a stop is in force{why}; send arm/clear before moving again", field="stopped")


class Arm(ABC):
    """connect / disconnect, pose, move, tap, unwind; stop halts further motion until clear, and so does
    any hardware error once a motion has started (``latching``)."""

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

    @abstractmethod
    def unwind(self, turns: int) -> Pose:
        """Lift clear of the object, turn θ by ``turns`` whole turns (2π each) in legs within the per-move
        rotation limit, come back down at the same x, y; return the pose reached."""

    @property
    def stopped(self) -> bool:
        return self.latch.stopped

    @property
    def fault(self) -> str:
        return self.latch.fault

    @contextmanager
    def latching(self, what: str) -> Iterator[None]:
        """Around the part of a motion that may move the arm: a hardware error (or any unexpected
        exception, raised as HardwareError) latches a fault; refusals (SafetyError, …) pass unchanged."""
        try:
            yield
        except HardwareError as exc:
            self.latch.latch_fault(f"{what}: {exc.message}")
            raise
        except EdgetraceError:
            raise
        except Exception as exc:
            error = HardwareError(f"{what} failed: {type(exc).__name__}: {exc}")
            self.latch.latch_fault(error.message)
            raise error from exc

    def stop(self, reason: str = "") -> None:
        """Refuse every further motion until ``clear`` (a press in progress still retracts)."""
        self.latch.stop(reason)

    def clear(self) -> None:
        """Lift a stop and a latched fault."""
        self.latch.clear()
