"""The ABB IRB120 backend of the arm interface: safety checks, frames and the cri socket client.

Every motion is planned as straight legs and the whole plan is checked against the limits before the
first byte is sent. A leg that fails (socket lost, timeout, refused) is never resent: the pose becomes
unknown, the arm reconnects and reads it, and the fault latches (every motion refused until clear);
after clear, the next motion starts from the pose read (retracting to the approach height first, if the
failed leg left the sensor pressed in).

θ is tracked unwrapped: the controller's quaternions cannot tell turns apart, so each pose read is taken
as the θ nearest the last one tracked. At the first connect that is the θ in (−180°, 180°] — the bridge
assumes axis 6 is not wound by a turn when it starts (unwind it on the pendant if it is).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_client import AbbClient
from edgetrace.services.arm.abb_protocol import CartesianPose, Zone
from edgetrace.services.arm.errors import ConnectionLost, ControllerUnreachable
from edgetrace.services.arm.settings import ArmSettings
from edgetrace.shared.arm import Arm, OnPress, Tapped
from edgetrace.shared.errors import HardwareError
from edgetrace.shared.limits import check_unwind_turns, unwind_angles
from edgetrace.shared.rig_messages import Pose

log = logging.getLogger(__name__)

Z_TOLERANCE_MM = 0.05  # a pose this close to the approach height needs no retract first


@dataclass(frozen=True)
class Leg:
    """One straight MoveL of a plan, ending at unwrapped ``theta_rad``; ``retract`` legs run even while a
    stop is in force."""

    name: str
    target: CartesianPose
    speed_mm_s: float
    theta_rad: float
    retract: bool = False


class AbbArm(Arm):
    """An IRB120 driven through the cri RAPID server (``abb_server.mod``)."""

    def __init__(self, settings: ArmSettings) -> None:
        super().__init__()
        self.settings = settings
        self.limits = settings.limits
        self._client = AbbClient(settings.host, settings.port, connect_timeout_s=settings.connect_timeout_s,
                                 reply_timeout_s=settings.reply_timeout_s)
        self._lock = threading.RLock()
        self._current: CartesianPose | None = None  # None: unknown, read it before moving
        self._known: Pose | None = None
        self._theta: float | None = None  # unwrapped θ of the sensor, None until first read
        self._speed: tuple[float, float] | None = None

    @property
    def is_connected(self) -> bool:
        return self._client.is_connected

    def connect(self) -> None:
        with self._lock:
            self._open()

    def disconnect(self) -> None:
        with self._lock:
            self._client.disconnect()
            self._current = None

    def known_pose(self) -> Pose | None:
        return self._known

    def pose(self) -> Pose:
        with self._lock:
            if self._ready_or_reconnect():
                return self._pose_of(self._current)
            return self._read_pose()

    def move(self, pose: Pose) -> Pose:
        with self._lock:
            self.latch.check()
            current = self._ready()
            legs = self._travel(current, pose)
            self._check_plan(current, legs)
            with self.latching("move"):
                self._run(legs, "move")
                return self._read_pose()

    def tap(self, pose: Pose, depth_mm: float | None = None, *, on_press: OnPress | None = None) -> Tapped:
        depth = self.settings.tap_depth_mm if depth_mm is None else depth_mm
        s = self.settings
        with self._lock:
            self.latch.check()
            current = self._ready()
            travel = self._travel(current, pose)
            above = frames.to_controller(pose, s.approach_z_mm)
            press = [Leg("tap press", frames.to_controller(pose, s.approach_z_mm + depth), s.tap_speed_mm_s,
                         pose.theta_rad),
                     Leg("tap retract", above, s.tap_speed_mm_s, pose.theta_rad, retract=True)]
            self._check_plan(current, [*travel, *press])
            with self.latching("tap"):
                self._run(travel, "tap approach")
                reached = self._read_pose()
                if on_press is not None:
                    on_press(reached)
                self._run(press, "tap")
                return Tapped(self._read_pose())

    def unwind(self, turns: int) -> Pose:
        """Lift ``unwind_lift_mm`` above the approach height, turn in legs within max_rotation_deg, come
        back down; the whole plan is checked before anything is sent."""
        check_unwind_turns(turns)
        s = self.settings
        with self._lock:
            self.latch.check()
            current = self._ready()
            theta = self._tracked()
            x, y = current.x, current.y
            self.limits.check_theta(theta, theta + 2 * math.pi * turns, per_move=False)  # before its legs
            high = s.approach_z_mm - s.unwind_lift_mm
            pressed = current.z - s.approach_z_mm > Z_TOLERANCE_MM
            lift = CartesianPose(x, y, high, current.qw, current.qx, current.qy, current.qz)
            legs = [Leg("lift to the unwind height", lift, s.tap_speed_mm_s, theta, retract=pressed)]
            angles = unwind_angles(theta, turns, self.limits.max_rotation_deg)
            legs += [Leg(f"unwind turn {i + 1}/{len(angles)}", frames.to_controller(Pose(x_mm=x, y_mm=y,
                         theta_rad=a), high), s.move_speed_mm_s, a) for i, a in enumerate(angles)]
            down = frames.to_controller(Pose(x_mm=x, y_mm=y, theta_rad=angles[-1]), s.approach_z_mm)
            legs.append(Leg("down to the approach height", down, s.tap_speed_mm_s, angles[-1]))
            self._check_plan(current, legs)
            with self.latching("unwind"):
                self._run(legs, "unwind")
                return self._read_pose()

    def _travel(self, current: CartesianPose, pose: Pose) -> list[Leg]:
        """Legs to ``pose`` at the approach height: straight up (or down) to it first if not there."""
        z = self.settings.approach_z_mm
        legs = []
        if abs(current.z - z) > Z_TOLERANCE_MM:
            up = CartesianPose(current.x, current.y, z, current.qw, current.qx, current.qy, current.qz)
            legs.append(Leg("retract to the approach height", up, self.settings.tap_speed_mm_s,
                            self._tracked(), retract=True))
        legs.append(Leg("travel", frames.to_controller(pose, z), self.settings.move_speed_mm_s,
                        pose.theta_rad))
        return legs

    def _check_plan(self, current: CartesianPose, legs: list[Leg]) -> None:
        """Check every leg (SafetyError names the limit) before anything is sent."""
        self.limits.check_speed(self.settings.move_speed_mm_s, self.settings.angular_speed_deg_s)
        self.limits.check_speed(self.settings.tap_speed_mm_s, self.settings.angular_speed_deg_s)
        start, theta = current, self._tracked()
        for leg in legs:
            self.limits.check_theta(theta, leg.theta_rad)
            self.limits.check_move(start, leg.target)
            start, theta = leg.target, leg.theta_rad

    def _tracked(self) -> float:
        assert self._theta is not None, "θ is read with the pose before any plan"
        return self._theta

    def _run(self, legs: list[Leg], what: str) -> None:
        for leg in legs:
            if not leg.retract:
                self.latch.check()
            try:
                self._send(leg)
            except HardwareError as exc:
                raise self._recover(exc, f"the {leg.name} leg of the {what}") from exc

    def _send(self, leg: Leg) -> None:
        assert self._current is not None
        speed = (leg.speed_mm_s, self.settings.angular_speed_deg_s)
        if speed != self._speed:
            self.limits.check_speed(*speed)
            self._client.set_speed(*speed)
            self._speed = speed
        duration = max(frames.distance_mm(self._current, leg.target) / speed[0],
                       frames.rotation_deg(self._current, leg.target) / speed[1])
        timeout = self.settings.reply_timeout_s + self.settings.move_timeout_factor * duration
        self._client.move_linear(leg.target, timeout_s=timeout)
        self._current = leg.target
        self._theta = leg.theta_rad

    def _recover(self, exc: HardwareError, during: str) -> HardwareError:
        """After a failed leg: forget the pose and read it again (reconnecting if the socket is gone);
        the leg itself is not resent. Returns the error to raise, saying what happened."""
        self._current = None
        still_connected = self._client.is_connected
        try:
            if still_connected:
                self._read_pose()
            else:
                self._reconnect()
        except HardwareError as again:
            return type(exc)(f"{during} failed: {exc.message}; reading the pose failed too ({again.message});"
                             " it will be read before any further motion")
        c = self._current
        at = f" at x={c.x:.2f}, y={c.y:.2f}, z={c.z:.2f} mm" if c is not None else ""
        how = "read the pose" if still_connected else "reconnected and read the pose"
        return type(exc)(f"{during} failed: {exc.message}; {how}{at}; nothing was resent")

    def _ready(self) -> CartesianPose:
        """The current pose, reconnecting and reading it first if it is unknown."""
        self._ready_or_reconnect()
        assert self._current is not None
        return self._current

    def _ready_or_reconnect(self) -> bool:
        """True if the pose was just read by a (re)connect; reconnects when it is unknown."""
        if self._client.is_connected and self._current is not None:
            return False
        self._reconnect()
        return True

    def _open(self) -> None:
        """Connect and configure the controller: tool, work object, fine zone; then read the pose."""
        s = self.settings
        self._current = None
        self._client.connect()
        log.info("ABB controller at %s: %s", self._client.address, self._client.info() or "(no info)")
        self._client.set_tool(frames.frame_pose(s.tcp))
        self._client.set_work_object(frames.frame_pose(s.work_frame))
        self._client.set_zone(Zone(fine=True))
        self._speed = None
        self._read_pose()

    def _reconnect(self) -> None:
        """Open the connection again, retrying for reconnect_timeout_s (the RAPID server restarts its
        listener only when the move it was running has finished)."""
        deadline = time.monotonic() + self.settings.reconnect_timeout_s
        delay = 0.02
        while True:
            try:
                self._open()
                return
            except (ControllerUnreachable, ConnectionLost) as exc:
                if time.monotonic() + delay > deadline:
                    raise ControllerUnreachable(
                        f"cannot reconnect to the ABB controller at {self._client.address} within"
                        f" {self.settings.reconnect_timeout_s:g} s: {exc.message}") from exc
                log.info("reconnecting to %s: %s", self._client.address, exc.message)
            time.sleep(delay)  # back off between connection attempts, not between protocol messages
            delay = min(delay * 2, 0.5)

    def _read_pose(self) -> Pose:
        try:
            cp = self._client.get_pose()
        except HardwareError:
            self._current = None
            raise
        self._current = cp
        return self._pose_of(cp)

    def _pose_of(self, cp: CartesianPose | None) -> Pose:
        """The planar pose of ``cp`` with θ unwrapped: the turn nearest the θ tracked (if any)."""
        assert cp is not None
        pose, _z = frames.from_controller(cp)
        if self._theta is not None:
            theta = self._theta + frames.wrap_angle(pose.theta_rad - self._theta)
            pose = Pose(x_mm=pose.x_mm, y_mm=pose.y_mm, theta_rad=theta)
        self._theta = pose.theta_rad
        self._known = pose
        return pose
