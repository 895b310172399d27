"""Serves one rig's arm keys (move, tap, pose, stop, clear) and publishes its tap events from any Arm
backend, so the ABB bridge and the sim service answer with the same keys, messages and errors.

A tap gets its id when it starts (above the pose, before the press): ``start`` is published then,
``end`` after the retract (with the number of frames the backend published), or ``failed`` if anything
goes wrong after the start. A tap refused before any motion publishes nothing and uses no id. Tap ids
increase from 1 per process.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable

from shared import keys
from shared.arm import Arm
from shared.bus import READ_CONCURRENCY, Bus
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


class ArmServer:
    """The arm keys of one rig, served from ``arm``; events go to ``publish``."""

    def __init__(self, arm: Arm, publish: Callable[[Message], None], *,
                 clock: Callable[[], float] = time.time) -> None:
        self.arm = arm
        self.publish = publish
        self.clock = clock
        self._ids = itertools.count(1)
        self._ids_lock = threading.Lock()

    def declare(self, bus: Bus, rig: str) -> None:
        """Declare the five queryables of ``rig``: every one but pose moves or latches the arm, so acts only
        on an explicit request to its exact key; stop has its own threads, never waiting behind a motion,
        and is not refused as busy while fewer than READ_CONCURRENCY stops are in hand."""
        bus.serve(keys.arm(rig, keys.ArmOp.MOVE), MoveRequest, self.move, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.TAP), TapRequest, self.tap, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.POSE), Empty, self.pose)
        bus.serve(keys.arm(rig, keys.ArmOp.STOP), StopRequest, self.stop, side_effect=True, pool=2,
                  concurrency=READ_CONCURRENCY)
        bus.serve(keys.arm(rig, keys.ArmOp.CLEAR), Empty, self.clear, side_effect=True)

    def move(self, request: MoveRequest) -> PoseReply:
        return PoseReply(pose=self.arm.move(request.pose), stopped=self.arm.stopped)

    def pose(self, _request: Empty) -> PoseReply:
        return PoseReply(pose=self.arm.pose(), stopped=self.arm.stopped)

    def stop(self, request: StopRequest) -> PoseReply:
        """Latch the stop first (no I/O, so a tap in progress cannot hold it up), then reply with the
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
        started: list[tuple[int, float]] = []

        def on_press(above: Pose) -> int:
            with self._ids_lock:
                tap_id = next(self._ids)
            started.append((tap_id, self.clock()))
            self.publish(TapEvent(tap_id=tap_id, phase="start", stamp_s=started[0][1], pose=above))
            return tap_id

        try:
            done = self.arm.tap(request.pose, request.depth_mm, on_press=on_press)
        except EdgetraceError as exc:
            self._failed(started, request.pose, exc)
            raise
        except Exception as exc:
            self._failed(started, request.pose, exc)
            raise HardwareError(f"tap failed: {type(exc).__name__}: {exc}") from exc
        tap_id, started_s = started[0]
        ended = self.clock()
        self.publish(TapEvent(tap_id=tap_id, phase="end", stamp_s=ended, pose=done.pose, frames=done.frames))
        return TapReply(tap_id=tap_id, pose=done.pose, started_s=started_s, ended_s=ended, frames=done.frames)

    def _failed(self, started: list[tuple[int, float]], pose: Pose, exc: BaseException) -> None:
        if started:
            log.warning("tap %d failed: %s", started[0][0], exc)
            where = self.arm.known_pose() or pose
            self.publish(TapEvent(tap_id=started[0][0], phase="failed", stamp_s=self.clock(), pose=where))
