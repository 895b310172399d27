"""The arm bridge service: serves the rig's arm keys (move, tap, pose, stop, clear) and publishes tap
events exactly as the sim service does, with an Arm backend (the ABB IRB120) behind them.

A tap publishes ``start`` (tap_id, the pose reached above the target) before the press and ``end``
after the retract, or ``failed`` if anything goes wrong; ``frames`` is 0 (the USB camera is read by the
pins service, not here). Tap ids increase from 1 per process, as in the sim service.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable

from services.arm.abb_arm import AbbArm
from services.arm.arm import Arm
from services.arm.settings import ArmSettings
from shared import keys
from shared.bus import Bus
from shared.config import rig_name
from shared.errors import EdgetraceError, HardwareError
from shared.messages import Message
from shared.rig_messages import (
    Empty,
    MoveRequest,
    Pose,
    PoseReply,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
)

log = logging.getLogger(__name__)


class ArmBridge:
    """The rig keys of one rig, served from ``arm``."""

    def __init__(self, arm: Arm, publish: Callable[[Message], None], *,
                 clock: Callable[[], float] = time.time) -> None:
        self.arm = arm
        self.publish = publish
        self.clock = clock
        self._ids = itertools.count(1)
        self._ids_lock = threading.Lock()

    def declare(self, bus: Bus, rig: str) -> None:
        """Declare the five queryables of ``rig``."""
        bus.serve(keys.arm(rig, keys.ArmOp.MOVE), MoveRequest, self.move)
        bus.serve(keys.arm(rig, keys.ArmOp.TAP), TapRequest, self.tap)
        bus.serve(keys.arm(rig, keys.ArmOp.POSE), Empty, self.pose)
        bus.serve(keys.arm(rig, keys.ArmOp.STOP), StopRequest, self.stop)
        bus.serve(keys.arm(rig, keys.ArmOp.CLEAR), Empty, self.clear)

    def move(self, request: MoveRequest) -> PoseReply:
        return PoseReply(pose=self.arm.move(request.pose), stopped=self.arm.stopped)

    def pose(self, _request: Empty) -> PoseReply:
        return PoseReply(pose=self.arm.pose(), stopped=self.arm.stopped)

    def stop(self, request: StopRequest) -> PoseReply:
        """Latch the stop first (no I/O, so it is not held up by a tap in progress), then reply with the
        last pose known."""
        self.arm.stop(request.reason)
        log.warning("stop requested%s", f": {request.reason}" if request.reason else "")
        known = self.arm.known_pose()
        if known is None:
            raise HardwareError("the stop is in force, but the arm's pose is not known yet (no controller)")
        return PoseReply(pose=known, stopped=True)

    def clear(self, _request: Empty) -> PoseReply:
        self.arm.clear()
        log.info("stop cleared")
        return PoseReply(pose=self.arm.pose(), stopped=False)

    def tap(self, request: TapRequest) -> TapReply:
        """A tap gets its id when it starts (above the pose, before the press), as in the sim service: a
        tap refused before any motion publishes nothing and uses no id."""
        started: list[tuple[int, float]] = []

        def on_press(above: Pose) -> None:
            with self._ids_lock:
                tap_id = next(self._ids)
            started.append((tap_id, self.clock()))
            self.publish(TapEvent(tap_id=tap_id, phase="start", stamp_s=started[0][1], pose=above))

        try:
            reached = self.arm.tap(request.pose, request.depth_mm, on_press=on_press)
        except EdgetraceError as exc:
            if started:
                log.warning("tap %d failed: %s", started[0][0], exc)
                where = self.arm.known_pose() or request.pose
                self.publish(TapEvent(tap_id=started[0][0], phase="failed", stamp_s=self.clock(), pose=where))
            raise
        tap_id, started_s = started[0]
        ended = self.clock()
        self.publish(TapEvent(tap_id=tap_id, phase="end", stamp_s=ended, pose=reached))
        return TapReply(tap_id=tap_id, pose=reached, started_s=started_s, ended_s=ended, frames=0)


def setup(bus: Bus) -> Callable[[], None]:
    """run_service's setup: connect to the controller (or retry on the first request) and serve."""
    settings = ArmSettings.from_env()
    rig = rig_name()
    arm = AbbArm(settings)
    try:
        arm.connect()
    except HardwareError as exc:
        log.warning("%s; the bridge will connect on the first request", exc)
    bridge = ArmBridge(arm, bus.publisher(keys.tap_events(rig)))
    bridge.declare(bus, rig)
    log.info("arm bridge for rig %r, controller %s:%d", rig, settings.host, settings.port)
    return arm.disconnect
