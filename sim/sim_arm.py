"""The simulated backend of the arm interface: a kinematic TacTip over a PyBullet stimulus whose taps
publish their rendered frames, so the sim service and the ABB bridge are one server over two arms."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from shared.arm import Arm, OnPress, Tapped
from shared.errors import HardwareError, SafetyError
from shared.messages import Array, Message
from shared.rig_messages import Frame, Pose
from sim.rig import SimRig, check_pose


class SimArm(Arm):
    """Moves and taps a SimRig; every frame of a tap goes to ``publish_frame`` between start and end."""

    def __init__(self, rig: SimRig, publish_frame: Callable[[Message], None]) -> None:
        super().__init__()
        self.rig = rig
        self._publish_frame = publish_frame
        self._lock = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return True

    def connect(self) -> None:
        """Nothing to connect: the world is in this process."""

    def disconnect(self) -> None:
        with self._lock:
            self.rig.close()

    def replace(self, rig: SimRig) -> SimRig:
        """Swap in a new rig (another stimulus or seed) between requests; returns the new one."""
        with self._lock:
            old, self.rig = self.rig, rig
            old.close()
            return rig

    def pose(self) -> Pose:
        with self._lock:
            return self.rig.pose

    def known_pose(self) -> Pose | None:
        return self.rig.pose

    def move(self, pose: Pose) -> Pose:
        with self._lock:
            self.latch.check()
            return self.rig.move(pose)

    def tap(self, pose: Pose, depth_mm: float | None = None, *, on_press: OnPress | None = None) -> Tapped:
        with self._lock:
            self.latch.check()
            check_pose(pose)
            tap_id = on_press(pose) if on_press is not None else 0
            try:
                result = self.rig.tap(pose, depth_mm)
            except SafetyError:
                raise
            except Exception as exc:
                raise HardwareError(f"sim tap {tap_id} failed: {type(exc).__name__}: {exc}") from exc
            for index, image in enumerate(result.frames):
                frame = Frame(tap_id=tap_id, index=index, stamp_s=time.time(), image=Array.of(image))
                self._publish_frame(frame)
            return Tapped(result.pose, frames=len(result.frames))
