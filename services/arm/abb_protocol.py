"""The binary socket protocol of the Bristol cri RAPID server (``abb_server.mod``), as pure functions.

A request is a big-endian ``>H`` command code followed by float32 fields, fixed in size per command.
A reply is a ``>H`` ack (1 OK, 0 error) followed by the command's data; ``close`` has no reply and
``info`` replies with ASCII text of at most 80 characters (a RAPID string), the only reply whose size
is not fixed. Quaternions are in ABB order (q1..q4 = w, x, y, z); lengths in mm, angles in degrees.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from edgetrace.services.arm.errors import ProtocolError

ACK_OK = 1
ACK_ERROR = 0
INFO_MAX_CHARS = 80
_F32_MAX = 3.4028234663852886e38


class Command(IntEnum):
    INFO = 0
    MOVE_JOINTS = 1
    MOVE_LINEAR = 2
    MOVE_CIRCULAR = 3
    SET_TOOL = 4
    SET_WORK_OBJECT = 5
    SET_SPEED = 6
    SET_ZONE = 7
    GET_JOINTS = 8
    GET_POSE = 9
    CLOSE = 99


REQUEST_FORMATS: dict[Command, str] = {
    Command.INFO: ">H",
    Command.MOVE_JOINTS: ">H6f",
    Command.MOVE_LINEAR: ">H7f",
    Command.MOVE_CIRCULAR: ">H14f",
    Command.SET_TOOL: ">H7f",
    Command.SET_WORK_OBJECT: ">H7f",
    Command.SET_SPEED: ">H2f",
    Command.SET_ZONE: ">HHfff",
    Command.GET_JOINTS: ">H",
    Command.GET_POSE: ">H",
    Command.CLOSE: ">H",
}

# replies of fixed size; INFO (ack + text) and CLOSE (nothing) are handled apart
REPLY_FORMATS: dict[Command, str] = {
    Command.MOVE_JOINTS: ">H",
    Command.MOVE_LINEAR: ">H",
    Command.MOVE_CIRCULAR: ">H",
    Command.SET_TOOL: ">H",
    Command.SET_WORK_OBJECT: ">H",
    Command.SET_SPEED: ">H",
    Command.SET_ZONE: ">H",
    Command.GET_JOINTS: ">H6f",
    Command.GET_POSE: ">H7f",
}

ACK_SIZE = struct.calcsize(">H")


@dataclass(frozen=True)
class CartesianPose:
    """A controller pose (robtarget position + orientation): mm and a unit quaternion w, x, y, z."""

    x: float
    y: float
    z: float
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0

    def values(self) -> tuple[float, ...]:
        return (self.x, self.y, self.z, self.qw, self.qx, self.qy, self.qz)


@dataclass(frozen=True)
class Zone:
    """Zone data: ``fine`` (a move is acknowledged when finished) or fly-by sizes (mm, mm, deg)."""

    fine: bool = True
    tcp_mm: float = 0.0
    ori_mm: float = 0.0
    ori_deg: float = 0.0


@dataclass(frozen=True)
class Reply:
    """A decoded reply: the ack and the data fields (floats, or the info text)."""

    command: Command
    ok: bool
    values: tuple[float, ...] = ()
    text: str = ""


def request_size(command: Command) -> int:
    return struct.calcsize(REQUEST_FORMATS[command])


def reply_size(command: Command) -> int | None:
    """Exact size of the reply to ``command``; None for info (variable text) and close (no reply)."""
    fmt = REPLY_FORMATS.get(command)
    return None if fmt is None else struct.calcsize(fmt)


def _floats(values: Sequence[float], count: int, what: str) -> tuple[float, ...]:
    if len(values) != count:
        raise ProtocolError(f"{what} needs {count} values; got {len(values)}")
    out = []
    for i, value in enumerate(values):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ProtocolError(f"{what}[{i}] must be a number; got {type(value).__name__} instead")
        if not math.isfinite(value) or abs(value) > _F32_MAX:
            raise ProtocolError(f"{what}[{i}] must be a finite float32; got {value} instead")
        out.append(float(value))
    return tuple(out)


def _pack(command: Command, *fields: float | int) -> bytes:
    return struct.pack(REQUEST_FORMATS[command], int(command), *fields)


def info() -> bytes:
    return _pack(Command.INFO)


def move_joints(joints_deg: Sequence[float]) -> bytes:
    return _pack(Command.MOVE_JOINTS, *_floats(joints_deg, 6, "joints_deg"))


def move_linear(pose: CartesianPose) -> bytes:
    return _pack(Command.MOVE_LINEAR, *_floats(pose.values(), 7, "pose"))


def move_circular(via: CartesianPose, end: CartesianPose) -> bytes:
    return _pack(Command.MOVE_CIRCULAR, *_floats(via.values(), 7, "via"), *_floats(end.values(), 7, "end"))


def set_tool(tcp: CartesianPose) -> bytes:
    return _pack(Command.SET_TOOL, *_floats(tcp.values(), 7, "tcp"))


def set_work_object(frame: CartesianPose) -> bytes:
    return _pack(Command.SET_WORK_OBJECT, *_floats(frame.values(), 7, "work_object"))


def set_speed(linear_mm_s: float, angular_deg_s: float) -> bytes:
    return _pack(Command.SET_SPEED, *_floats((linear_mm_s, angular_deg_s), 2, "speed"))


def set_zone(zone: Zone) -> bytes:
    sizes = _floats((zone.tcp_mm, zone.ori_mm, zone.ori_deg), 3, "zone")
    return _pack(Command.SET_ZONE, 1 if zone.fine else 0, *sizes)


def get_joints() -> bytes:
    return _pack(Command.GET_JOINTS)


def get_pose() -> bytes:
    return _pack(Command.GET_POSE)


def close() -> bytes:
    return _pack(Command.CLOSE)


def command_of(data: bytes) -> Command | None:
    """The command code at the head of a request, or None for a code the protocol does not define."""
    if len(data) < ACK_SIZE:
        raise ProtocolError(f"a request needs at least {ACK_SIZE} bytes; got {len(data)}")
    (code,) = struct.unpack_from(">H", data)
    try:
        return Command(code)
    except ValueError:
        return None


def decode_request(data: bytes) -> tuple[Command, tuple[float, ...]]:
    """(command, fields) of one complete request frame; the size must be exact. For set zone the
    fields are (fine flag, tcp_mm, ori_mm, ori_deg)."""
    command = command_of(data)
    if command is None:
        raise ProtocolError(f"unknown command code {struct.unpack_from('>H', data)[0]}")
    want = request_size(command)
    if len(data) != want:
        raise ProtocolError(f"{command.name} requests are {want} bytes; got {len(data)}")
    return command, tuple(float(v) for v in struct.unpack(REQUEST_FORMATS[command], data)[1:])


def encode_reply(command: Command | None, ok: bool, values: Sequence[float] = (), text: str = "") -> bytes:
    """A reply frame as the RAPID server sends it (used by test doubles and round-trip tests)."""
    ack = struct.pack(">H", ACK_OK if ok else ACK_ERROR)
    if not ok or command is None:
        return ack
    if command is Command.INFO:
        raw = text.encode("ascii")[:INFO_MAX_CHARS]
        return ack + raw
    fmt = REPLY_FORMATS[command]
    count = (struct.calcsize(fmt) - ACK_SIZE) // 4
    return struct.pack(fmt, ACK_OK, *_floats(values, count, f"{command.name} reply"))


def decode_ack(data: bytes) -> bool:
    if len(data) != ACK_SIZE:
        raise ProtocolError(f"an ack is {ACK_SIZE} bytes; got {len(data)}")
    (ack,) = struct.unpack(">H", data)
    if ack not in (ACK_OK, ACK_ERROR):
        raise ProtocolError(f"an ack must be {ACK_OK} or {ACK_ERROR}; got {ack}")
    return ack == ACK_OK


def decode_reply(command: Command, data: bytes) -> Reply:
    """Decode one complete reply to ``command``; an error ack is 2 bytes whatever the command."""
    if command is Command.CLOSE:
        raise ProtocolError("close has no reply")
    ok = decode_ack(bytes(data[:ACK_SIZE])) if len(data) >= ACK_SIZE else decode_ack(bytes(data))
    if not ok:
        if len(data) != ACK_SIZE:
            raise ProtocolError(f"an error reply is {ACK_SIZE} bytes; got {len(data)}")
        return Reply(command, False)
    if command is Command.INFO:
        text = bytes(data[ACK_SIZE:])
        if len(text) > INFO_MAX_CHARS:
            raise ProtocolError(f"info text is at most {INFO_MAX_CHARS} characters; got {len(text)}")
        return Reply(command, True, text=text.decode("ascii", "replace"))
    want = reply_size(command)
    if len(data) != want:
        raise ProtocolError(f"{command.name} replies are {want} bytes; got {len(data)}")
    return Reply(command, True, tuple(float(v) for v in struct.unpack(REPLY_FORMATS[command], data)[1:]))
