"""Serves one rig's arm keys (move, tap, unwind, pose, stop, clear, lease, release) and publishes its tap
events from any Arm backend, so the ABB bridge and the sim service answer with the same keys, messages and
errors.

The rig lease (``edgetrace.shared.lease``) is arbitrated here: while it is held, move, tap, unwind and clear
need its lease_id (Conflict naming the holder otherwise); stop and pose are served to anyone. A hardware error
during a motion latches in the arm: every motion is refused (``unsafe``, field ``fault``) until clear.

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

from edgetrace.shared import keys
from edgetrace.shared.arm import Arm
from edgetrace.shared.bus import READ_CONCURRENCY, Bus
from edgetrace.shared.errors import EdgetraceError, HardwareError
from edgetrace.shared.lease import LeaseTable
from edgetrace.shared.messages import Message
from edgetrace.shared.rig_messages import (
    ClearRequest,
    Empty,
    LeaseReply,
    LeaseRequest,
    MoveRequest,
    Pose,
    PoseReply,
    ReleaseRequest,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
    UnwindRequest,
)

log = logging.getLogger(__name__)


class ArmServer:
    """The arm keys of one rig, served from ``arm``; events go to ``publish``."""

    def __init__(self, arm: Arm, publish: Callable[[Message], None], *,
                 clock: Callable[[], float] = time.time, leases: LeaseTable | None = None) -> None:
        self.arm = arm
        self.publish = publish
        self.clock = clock
        self.leases = leases or LeaseTable()
        self._ids = itertools.count(1)
        self._ids_lock = threading.Lock()

    def declare(self, bus: Bus, rig: str) -> None:
        """Declare the eight queryables of ``rig`` and watch liveliness for the lease. Every one but pose
        moves, latches or leases the arm, so acts only on an explicit request to its exact key; stop has
        its own threads, never waiting behind a motion, and is not refused as busy while fewer than
        READ_CONCURRENCY stops are in hand."""
        bus.watch_alive(self.leases.on_alive)
        bus.serve(keys.arm(rig, keys.ArmOp.MOVE), MoveRequest, self.move, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.TAP), TapRequest, self.tap, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.UNWIND), UnwindRequest, self.unwind, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.POSE), Empty, self.pose)
        bus.serve(keys.arm(rig, keys.ArmOp.STOP), StopRequest, self.stop, side_effect=True, pool=2,
                  concurrency=READ_CONCURRENCY)
        bus.serve(keys.arm(rig, keys.ArmOp.CLEAR), ClearRequest, self.clear, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.LEASE), LeaseRequest, self.lease, side_effect=True)
        bus.serve(keys.arm(rig, keys.ArmOp.RELEASE), ReleaseRequest, self.release, side_effect=True)

    def _reply(self, pose: Pose) -> PoseReply:
        return PoseReply(pose=pose, stopped=self.arm.stopped, fault=self.arm.fault, holder=self.leases.holder)

    def move(self, request: MoveRequest) -> PoseReply:
        self.leases.check(request.lease_id, "move")
        return self._reply(self.arm.move(request.pose))

    def unwind(self, request: UnwindRequest) -> PoseReply:
        self.leases.check(request.lease_id, "unwind")
        return self._reply(self.arm.unwind(request.turns))

    def pose(self, _request: Empty) -> PoseReply:
        return self._reply(self.arm.pose())

    def stop(self, request: StopRequest) -> PoseReply:
        """Latch the stop first (no I/O, so a tap in progress cannot hold it up), then reply with the
        last pose known. Served to anyone, lease or not."""
        self.arm.stop(request.reason)
        log.warning("stop requested%s", f": {request.reason}" if request.reason else "")
        known = self.arm.known_pose()
        if known is None:
            raise HardwareError("the stop is in force, but the arm's pose is not known yet (no controller)")
        return self._reply(known)

    def clear(self, request: ClearRequest) -> PoseReply:
        self.leases.check(request.lease_id, "clear")
        fault = self.arm.fault
        self.arm.clear()
        log.info("stop cleared%s", f" (it held a hardware fault: {fault})" if fault else "")
        return self._reply(self.arm.pose())

    def lease(self, request: LeaseRequest) -> LeaseReply:
        granted = self.leases.acquire(request.holder, request.alive_key)
        return LeaseReply(lease_id=granted.lease_id, holder=granted.holder)

    def release(self, request: ReleaseRequest) -> LeaseReply:
        released = self.leases.release(request.lease_id)
        return LeaseReply(lease_id=released.lease_id, holder=released.holder)

    def tap(self, request: TapRequest) -> TapReply:
        self.leases.check(request.lease_id, "tap")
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
