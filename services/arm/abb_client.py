"""A socket client for the cri RAPID server: one request, one exactly-sized reply, a deadline on every
reply, no sleeps. Socket errors become edgetrace.services.arm.errors (HardwareError) at this boundary.

A request that loses its socket or times out is never resent: its effect on the arm is unknown, so the
client closes the socket and raises ConnectionLost; the caller reconnects and reads the pose.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections.abc import Sequence

from edgetrace.services.arm import abb_protocol as proto
from edgetrace.services.arm.abb_protocol import CartesianPose, Command, Zone
from edgetrace.services.arm.errors import (
    ConnectionLost,
    ControllerRefused,
    ControllerUnreachable,
    ProtocolError,
    ReplyTimeout,
)

log = logging.getLogger(__name__)

# the info text has no length on the wire; it arrives in one send, so a short quiet gap ends it
INFO_QUIET_S = 0.1


class AbbClient:
    """One TCP connection to the RAPID server. Thread-safe: requests are serialised."""

    def __init__(self, host: str, port: int, *, connect_timeout_s: float = 3.0, reply_timeout_s: float = 2.0):
        self.host = host
        self.port = port
        self.connect_timeout_s = connect_timeout_s
        self.reply_timeout_s = reply_timeout_s
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def is_connected(self) -> bool:
        return self._sock is not None

    def __enter__(self) -> AbbClient:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def connect(self) -> None:
        """Open the TCP connection (closing any previous one)."""
        self._drop()
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
        except OSError as exc:
            raise ControllerUnreachable(f"cannot reach the ABB controller at {self.address}: {exc}") from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock

    def disconnect(self) -> None:
        """Send close (the server then waits for a new client) and close the socket; never raises."""
        with self._lock:
            if self._sock is not None:
                try:
                    self._sock.settimeout(self.reply_timeout_s)
                    self._sock.sendall(proto.close())
                except OSError:
                    log.debug("close request not sent", exc_info=True)
            self._drop()

    def info(self) -> str:
        return self._request(Command.INFO, proto.info()).text

    def move_joints(self, joints_deg: Sequence[float], *, timeout_s: float | None = None) -> None:
        self._request(Command.MOVE_JOINTS, proto.move_joints(joints_deg), timeout_s)

    def move_linear(self, pose: CartesianPose, *, timeout_s: float | None = None) -> None:
        """MoveL to ``pose`` in the work object; with a fine zone this returns when the move is done."""
        self._request(Command.MOVE_LINEAR, proto.move_linear(pose), timeout_s)

    def move_circular(self, via: CartesianPose, end: CartesianPose, *,
                      timeout_s: float | None = None) -> None:
        self._request(Command.MOVE_CIRCULAR, proto.move_circular(via, end), timeout_s)

    def set_tool(self, tcp: CartesianPose) -> None:
        self._request(Command.SET_TOOL, proto.set_tool(tcp))

    def set_work_object(self, frame: CartesianPose) -> None:
        self._request(Command.SET_WORK_OBJECT, proto.set_work_object(frame))

    def set_speed(self, linear_mm_s: float, angular_deg_s: float) -> None:
        self._request(Command.SET_SPEED, proto.set_speed(linear_mm_s, angular_deg_s))

    def set_zone(self, zone: Zone) -> None:
        self._request(Command.SET_ZONE, proto.set_zone(zone))

    def get_joints(self) -> tuple[float, ...]:
        return self._request(Command.GET_JOINTS, proto.get_joints()).values

    def get_pose(self) -> CartesianPose:
        return CartesianPose(*self._request(Command.GET_POSE, proto.get_pose()).values)

    def _request(self, command: Command, frame: bytes, timeout_s: float | None = None) -> proto.Reply:
        """Send one frame and read its whole reply before ``timeout_s`` (default reply_timeout_s)."""
        with self._lock:
            sock = self._sock
            if sock is None:
                raise ConnectionLost(f"not connected to the ABB controller at {self.address}")
            deadline = time.monotonic() + (self.reply_timeout_s if timeout_s is None else timeout_s)
            try:
                sock.settimeout(max(deadline - time.monotonic(), 1e-3))
                sock.sendall(frame)
                data = self._read_reply(sock, command, deadline)
            except TimeoutError as exc:
                self._drop()
                waited = self.reply_timeout_s if timeout_s is None else timeout_s
                raise ReplyTimeout(
                    f"no reply to {command.name} from {self.address} within {waited:g} s;"
                    " the connection was closed and the request is not resent") from exc
            except OSError as exc:
                self._drop()
                raise ConnectionLost(
                    f"lost the connection to {self.address} during {command.name} ({exc});"
                    " the request is not resent") from exc
            except ProtocolError:
                self._drop()
                raise
        reply = proto.decode_reply(command, data)
        if not reply.ok:
            raise ControllerRefused(f"the controller refused {command.name} (ack 0)")
        return reply

    def _read_reply(self, sock: socket.socket, command: Command, deadline: float) -> bytes:
        ack = _recv_exact(sock, proto.ACK_SIZE, deadline)
        if not proto.decode_ack(ack):
            return ack
        if command is Command.INFO:
            return ack + _recv_quiet(sock, proto.INFO_MAX_CHARS, deadline)
        size = proto.reply_size(command)
        assert size is not None
        return ack + _recv_exact(sock, size - proto.ACK_SIZE, deadline)

    def _drop(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None


def _recv_exact(sock: socket.socket, size: int, deadline: float) -> bytes:
    """Exactly ``size`` bytes, however the stream splits them; TimeoutError at ``deadline``."""
    buf = bytearray()
    while len(buf) < size:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(f"{len(buf)} of {size} bytes before the deadline")
        sock.settimeout(remaining)
        chunk = sock.recv(size - len(buf))
        if not chunk:
            raise ConnectionResetError(f"the controller closed the connection after {len(buf)} of {size}"
                                       " bytes")
        buf += chunk
    return bytes(buf)


def _recv_quiet(sock: socket.socket, limit: int, deadline: float) -> bytes:
    """Bytes until ``limit``, a quiet gap of INFO_QUIET_S, or the deadline (for the unsized info text)."""
    buf = bytearray()
    while len(buf) < limit:
        wait = min(INFO_QUIET_S, deadline - time.monotonic())
        if wait <= 0 or not select.select([sock], [], [], wait)[0]:
            break
        chunk = sock.recv(limit - len(buf))
        if not chunk:
            break
        buf += chunk
    return bytes(buf)
