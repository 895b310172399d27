"""A loopback stand-in for the cri RAPID server (``abb_server.mod``) speaking exactly its frames.

It keeps a pose in the work object, moves it at the commanded speed (a MoveL takes distance / v_tcp or
rotation / v_ori, whichever is longer, of real time), acknowledges fine-point moves when they finish,
answers ack 0 to unknown codes and to poses out of reach, and on close (99) drops the client and
waits for the next, as the RAPID server does. Test knobs: ``byte_by_byte`` sends every reply one byte
at a time; ``drop_during_move(n)`` closes the socket halfway through the n-th next move (the move still
finishes, as on the real controller, before a new client is accepted); ``stall`` withholds replies.
No inverse kinematics: get joints returns the last joints commanded.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from dataclasses import dataclass, field

from edgetrace.services.arm import abb_protocol as proto
from edgetrace.services.arm import frames
from edgetrace.services.arm.abb_protocol import CartesianPose, Command

MOVES = (Command.MOVE_JOINTS, Command.MOVE_LINEAR, Command.MOVE_CIRCULAR)
INFO_TEXT = "FAKE-120-0001, 6.08.0134, IRB 120-3/0.6, 127.0.0.1"


@dataclass
class Received:
    """One request as the fake saw it (command None: an unknown code)."""

    command: Command | None
    fields: tuple[float, ...]
    connection: int


@dataclass
class FakeState:
    pose: CartesianPose = field(default_factory=lambda: CartesianPose(0.0, 0.0, 0.0))
    joints: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 90.0, 0.0)
    tool: CartesianPose = field(default_factory=lambda: CartesianPose(0.0, 0.0, 0.0))
    work_object: CartesianPose = field(default_factory=lambda: CartesianPose(0.0, 0.0, 0.0))
    speed: tuple[float, float] = (100.0, 50.0)  # RAPID's InitializeRobotConfig
    zone: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)


class FakeController:
    """Serve one client at a time on 127.0.0.1:<free port> from a background thread."""

    def __init__(self, *, pose: CartesianPose | None = None, byte_by_byte: bool = False,
                 reach_mm: float = 580.0) -> None:
        self.state = FakeState()
        if pose is not None:
            self.state.pose = pose
        self.byte_by_byte = byte_by_byte
        self.reach_mm = reach_mm
        self.received: list[Received] = []
        self.connections = 0
        self.stall = threading.Event()
        self._drop_at: int | None = None
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._client: socket.socket | None = None
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(1)
        self.port: int = self._server.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="fake-abb", daemon=True)

    def __enter__(self) -> FakeController:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._closing.set()
        self.stall.clear()
        for sock in (self._client, self._server):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()
        self._thread.join(timeout=5)

    @property
    def moves(self) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.command in MOVES]

    def commands(self) -> list[Command | None]:
        with self._lock:
            return [r.command for r in self.received]

    def drop_during_move(self, n: int = 1) -> None:
        """Close the client's socket halfway through the ``n``-th move from now."""
        with self._lock:
            self._drop_at = len([r for r in self.received if r.command in MOVES]) + n

    def _serve(self) -> None:
        while not self._closing.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self.connections += 1
                self._client = client
            with contextlib.suppress(OSError):
                self._serve_client(client)
            client.close()

    def _serve_client(self, client: socket.socket) -> None:
        while True:
            head = _recv_exact(client, proto.ACK_SIZE)
            if head is None:
                return
            command = proto.command_of(head)
            if command is None:
                client.setblocking(False)
                try:
                    rest = client.recv(4096)
                except BlockingIOError:
                    rest = b""
                client.setblocking(True)
                self._record(None, tuple(head + rest))
                self._reply(client, proto.encode_reply(None, False))
                continue
            body = _recv_exact(client, proto.request_size(command) - proto.ACK_SIZE)
            if body is None:
                return
            command, fields = proto.decode_request(head + body)
            self._record(command, fields)
            if command is Command.CLOSE:
                return
            reply = self._perform(client, command, fields)
            if reply is None:
                return  # dropped mid-move
            while self.stall.is_set() and not self._closing.is_set():
                time.sleep(0.005)
            self._reply(client, reply)

    def _record(self, command: Command | None, fields: tuple[float, ...]) -> None:
        with self._lock:
            self.received.append(Received(command, fields, self.connections))

    def _reply(self, client: socket.socket, data: bytes) -> None:
        if not self.byte_by_byte:
            client.sendall(data)
            return
        for i in range(len(data)):
            client.sendall(data[i:i + 1])
            time.sleep(0.001)  # make each byte its own segment, so the client sees partial reads

    def _perform(self, client: socket.socket, command: Command, fields: tuple[float, ...]) -> bytes | None:
        s = self.state
        if command is Command.INFO:
            return proto.encode_reply(command, True, text=INFO_TEXT)
        if command is Command.GET_POSE:
            return proto.encode_reply(command, True, s.pose.values())
        if command is Command.GET_JOINTS:
            return proto.encode_reply(command, True, s.joints)
        if command is Command.SET_TOOL:
            s.tool = CartesianPose(*fields)
        elif command is Command.SET_WORK_OBJECT:
            s.work_object = CartesianPose(*fields)
        elif command is Command.SET_SPEED:
            s.speed = (fields[0], fields[1])
        elif command is Command.SET_ZONE:
            s.zone = fields
        elif command is Command.MOVE_JOINTS:
            s.joints = fields
            if not self._move_for(client, abs(max(fields, key=abs)) / s.speed[1], None):
                return None
        else:
            target = CartesianPose(*fields[-7:])
            if not self._reachable(target) or (command is Command.MOVE_CIRCULAR
                                               and not self._reachable(CartesianPose(*fields[:7]))):
                return proto.encode_reply(command, False)
            duration = max(frames.distance_mm(s.pose, target) / s.speed[0],
                           frames.rotation_deg(s.pose, target) / s.speed[1])
            if not self._move_for(client, duration, target):
                return None
        return proto.encode_reply(command, True)

    def _move_for(self, client: socket.socket, duration_s: float, target: CartesianPose | None) -> bool:
        """Run a move for its duration; False if the socket was dropped halfway (the move finishes)."""
        with self._lock:
            n = len([r for r in self.received if r.command in MOVES])
            drop = self._drop_at is not None and n >= self._drop_at
            if drop:
                self._drop_at = None
        if drop:
            time.sleep(duration_s / 2)
            client.shutdown(socket.SHUT_RDWR)
            time.sleep(duration_s / 2)
        else:
            time.sleep(duration_s)
        if target is not None:
            self.state.pose = target
        return not drop

    def _reachable(self, pose: CartesianPose) -> bool:
        """Out of reach: farther than ``reach_mm`` from the work object's origin (no kinematics here)."""
        return math.hypot(pose.x, pose.y, pose.z) <= self.reach_mm


def _recv_exact(sock: socket.socket, size: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < size:
        chunk = sock.recv(size - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)
