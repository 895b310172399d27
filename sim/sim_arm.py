"""The simulated backend of the arm interface: a kinematic TacTip over a PyBullet stimulus whose taps
publish their rendered frames, so the sim service and the ABB bridge are one server over two arms.

It enforces the same rotation limits as the bridge: a turn per move (``max_rotation_deg``) and the
unwrapped θ commanded within ±``max_total_rotation_deg`` of the work frame's 0; an unwind turns back in
legs within the first. A failure of the simulator during a motion latches like a hardware error."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from edgetrace.shared.arm import Arm, OnPress, Tapped
from edgetrace.shared.limits import (
    MAX_ROTATION_DEG,
    MAX_TOTAL_ROTATION_DEG,
    check_rotation,
    check_total_rotation_limit,
    check_unwind_turns,
    unwind_angles,
)
from edgetrace.shared.messages import Array, Message
from edgetrace.shared.rig_messages import Frame, Pose
from edgetrace.sim.rig import SimRig, check_pose


class SimArm(Arm):
    """Moves and taps a SimRig; every frame of a tap goes to ``publish_frame`` between start and end."""

    def __init__(self, rig: SimRig, publish_frame: Callable[[Message], None], *,
                 max_rotation_deg: float = MAX_ROTATION_DEG,
                 max_total_rotation_deg: float = MAX_TOTAL_ROTATION_DEG) -> None:
        super().__init__()
        check_total_rotation_limit(max_rotation_deg, max_total_rotation_deg)
        self.max_rotation_deg = max_rotation_deg
        self.max_total_rotation_deg = max_total_rotation_deg
        self.rig = rig
        self._publish_frame = publish_frame
        self._lock = threading.Lock()
        self._theta = rig.pose.theta_rad  # the θ last commanded, unwrapped

    @property
    def is_connected(self) -> bool:
        return True

    def connect(self) -> None:
        """Nothing to connect: the world is in this process."""

    def disconnect(self) -> None:
        with self._lock:
            self.rig.close()

    def replace(self, rig: SimRig) -> SimRig:
        """Swap in a new rig (another stimulus or seed) between requests; returns the new one (whose
        sensor starts at its own pose, so θ is tracked from there)."""
        with self._lock:
            old, self.rig = self.rig, rig
            old.close()
            self._theta = rig.pose.theta_rad
            return rig

    def pose(self) -> Pose:
        with self._lock:
            return self.rig.pose

    def known_pose(self) -> Pose | None:
        return self.rig.pose

    def move(self, pose: Pose) -> Pose:
        with self._lock:
            self.latch.check()
            self._check_theta(pose.theta_rad)
            with self.latching("move"):
                reached = self.rig.move(pose)
            self._theta = pose.theta_rad
            return reached

    def tap(self, pose: Pose, depth_mm: float | None = None, *, on_press: OnPress | None = None) -> Tapped:
        with self._lock:
            self.latch.check()
            check_pose(pose)
            self._check_theta(pose.theta_rad)
            tap_id = on_press(pose) if on_press is not None else 0
            with self.latching(f"sim tap {tap_id}"):
                result = self.rig.tap(pose, depth_mm)
            self._theta = pose.theta_rad
            for index, image in enumerate(result.frames):
                frame = Frame(tap_id=tap_id, index=index, stamp_s=time.time(), image=Array.of(image))
                self._publish_frame(frame)
            return Tapped(result.pose, frames=len(result.frames))

    def unwind(self, turns: int) -> Pose:
        """Turn in the air at the current x, y (the kinematic sensor is always clear of the object between
        taps), leg by leg, each within max_rotation_deg; a stop between legs holds the rest."""
        check_unwind_turns(turns)
        with self._lock:
            self.latch.check()
            self._check_theta(self._theta + 2 * math.pi * turns, per_move=False)
            here = self.rig.pose
            for theta in unwind_angles(self._theta, turns, self.max_rotation_deg):
                self.latch.check()
                self._check_theta(theta)
                with self.latching("sim unwind"):
                    self.rig.move(Pose(x_mm=here.x_mm, y_mm=here.y_mm, theta_rad=theta))
                self._theta = theta
            return self.rig.pose

    def _check_theta(self, target_rad: float, *, per_move: bool = True) -> None:
        limit = self.max_rotation_deg if per_move else math.inf
        check_rotation(self._theta, target_rad, max_rotation_deg=limit,
                       max_total_rotation_deg=self.max_total_rotation_deg)
