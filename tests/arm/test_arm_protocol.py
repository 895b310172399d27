"""The cri binary protocol: exact sizes, byte layouts and round trips of every command, pure functions."""

from __future__ import annotations

import math
import struct

import pytest

from edgetrace.services.arm import abb_protocol as proto
from edgetrace.services.arm.abb_protocol import CartesianPose, Command, Zone
from edgetrace.services.arm.errors import ProtocolError

POSE = CartesianPose(12.5, -3.25, 89.0, 0.5, 0.5, -0.5, 0.5)
VIA = CartesianPose(1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0)

# every request, its exact size in bytes and the fields it should decode to
REQUESTS = [
    (proto.info(), Command.INFO, 2, ()),
    (proto.move_joints([1, 2, 3, 4, 5, 6]), Command.MOVE_JOINTS, 26, (1, 2, 3, 4, 5, 6)),
    (proto.move_linear(POSE), Command.MOVE_LINEAR, 30, POSE.values()),
    (proto.move_circular(VIA, POSE), Command.MOVE_CIRCULAR, 58, VIA.values() + POSE.values()),
    (proto.set_tool(POSE), Command.SET_TOOL, 30, POSE.values()),
    (proto.set_work_object(POSE), Command.SET_WORK_OBJECT, 30, POSE.values()),
    (proto.set_speed(25.0, 30.0), Command.SET_SPEED, 10, (25.0, 30.0)),
    (proto.set_zone(Zone(fine=False, tcp_mm=1.0, ori_mm=2.0, ori_deg=0.5)), Command.SET_ZONE, 16,
     (0, 1, 2, 0.5)),
    (proto.get_joints(), Command.GET_JOINTS, 2, ()),
    (proto.get_pose(), Command.GET_POSE, 2, ()),
    (proto.close(), Command.CLOSE, 2, ()),
]


@pytest.mark.parametrize(("frame", "command", "size", "fields"), REQUESTS, ids=[r[1].name for r in REQUESTS])
def test_every_request_has_its_exact_size_and_round_trips(frame, command, size, fields):
    assert len(frame) == size == proto.request_size(command)
    assert struct.unpack_from(">H", frame)[0] == command.value
    decoded, values = proto.decode_request(frame)
    assert decoded is command
    assert values == pytest.approx(fields)


def test_set_zone_is_code_flag_and_three_floats_big_endian():
    frame = proto.set_zone(Zone(fine=True))
    assert frame == struct.pack(">HHfff", 7, 1, 0.0, 0.0, 0.0)
    assert frame[:4] == b"\x00\x07\x00\x01"


def test_move_linear_layout_is_big_endian_float32():
    frame = proto.move_linear(CartesianPose(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    assert frame[:2] == b"\x00\x02"
    assert frame[2:6] == struct.pack(">f", 1.0) == b"\x3f\x80\x00\x00"


@pytest.mark.parametrize(("frame", "command", "size", "fields"), REQUESTS, ids=[r[1].name for r in REQUESTS])
def test_a_truncated_or_padded_request_is_refused(frame, command, size, fields):
    with pytest.raises(ProtocolError, match=f"{command.name} requests are {size} bytes"):
        proto.decode_request(frame + b"\x00")
    if size > 2:
        with pytest.raises(ProtocolError, match=f"{command.name} requests are {size} bytes"):
            proto.decode_request(frame[:-1])


REPLIES = [
    (Command.MOVE_JOINTS, (), 2), (Command.MOVE_LINEAR, (), 2), (Command.MOVE_CIRCULAR, (), 2),
    (Command.SET_TOOL, (), 2), (Command.SET_WORK_OBJECT, (), 2), (Command.SET_SPEED, (), 2),
    (Command.SET_ZONE, (), 2), (Command.GET_JOINTS, (1, 2, 3, 4, 5, 6), 26),
    (Command.GET_POSE, POSE.values(), 30),
]


@pytest.mark.parametrize(("command", "values", "size"), REPLIES, ids=[r[0].name for r in REPLIES])
def test_every_reply_has_its_exact_size_and_round_trips(command, values, size):
    data = proto.encode_reply(command, True, values)
    assert len(data) == size == proto.reply_size(command)
    reply = proto.decode_reply(command, data)
    assert reply.ok and reply.values == pytest.approx(values)
    with pytest.raises(ProtocolError, match="replies are"):
        proto.decode_reply(command, data + b"\x00")


def test_info_reply_is_ack_then_ascii_text():
    data = proto.encode_reply(Command.INFO, True, text="120-500123, 6.08, IRB 120, 192.168.125.1")
    assert data[:2] == b"\x00\x01"
    assert proto.decode_reply(Command.INFO, data).text == "120-500123, 6.08, IRB 120, 192.168.125.1"
    assert proto.reply_size(Command.INFO) is None


def test_an_error_ack_is_two_bytes_whatever_the_command():
    data = proto.encode_reply(Command.GET_POSE, False)
    assert data == b"\x00\x00"
    assert proto.decode_reply(Command.GET_POSE, data).ok is False
    with pytest.raises(ProtocolError, match="ack must be 1 or 0"):
        proto.decode_reply(Command.MOVE_LINEAR, b"\x00\x05")


def test_close_has_no_reply_and_unknown_codes_are_recognised():
    assert proto.reply_size(Command.CLOSE) is None
    with pytest.raises(ProtocolError, match="close has no reply"):
        proto.decode_reply(Command.CLOSE, b"\x00\x01")
    assert proto.command_of(struct.pack(">H", 42)) is None
    with pytest.raises(ProtocolError, match="unknown command code 42"):
        proto.decode_request(struct.pack(">H", 42))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e39])
def test_values_a_float32_cannot_carry_are_refused(bad):
    with pytest.raises(ProtocolError, match=r"pose\[2\] must be a finite float32"):
        proto.move_linear(CartesianPose(0.0, 0.0, bad))
    with pytest.raises(ProtocolError, match=r"speed\[1\] must be a finite float32"):
        proto.set_speed(10.0, bad)


@pytest.mark.parametrize("bad", ["1", None, True, [1.0]])
def test_values_of_the_wrong_type_are_refused(bad):
    with pytest.raises(ProtocolError, match=r"joints_deg\[3\] must be a number"):
        proto.move_joints([0, 0, 0, bad, 0, 0])


def test_a_wrong_number_of_joints_is_refused():
    with pytest.raises(ProtocolError, match="joints_deg needs 6 values; got 5"):
        proto.move_joints([0, 0, 0, 0, 0])
