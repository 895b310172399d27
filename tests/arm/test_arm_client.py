"""The socket client against the fake controller on loopback: every command, partial reads, timeouts,
refusals, dropped sockets."""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest

from edgetrace.services.arm.abb_client import AbbClient, _recv_exact
from edgetrace.services.arm.abb_protocol import CartesianPose, Command, Zone
from edgetrace.services.arm.errors import (
    ConnectionLost,
    ControllerRefused,
    ControllerUnreachable,
    ReplyTimeout,
)
from edgetrace.shared.errors import HardwareError
from edgetrace.shared.router import free_port

from .fake_controller import INFO_TEXT, FakeController

TARGET = CartesianPose(10.0, -5.0, 2.0, 1.0, 0.0, 0.0, 0.0)


def exercise_every_command(client: AbbClient, fake: FakeController) -> None:
    assert client.info() == INFO_TEXT
    client.set_tool(CartesianPose(0, 0, 89.1, 1, 0, 0, 0))
    client.set_work_object(CartesianPose(400, 0, 300, 0, 0, 1, 0))
    client.set_speed(1000.0, 3600.0)
    client.set_zone(Zone(fine=True))
    client.move_linear(TARGET)
    assert client.get_pose() == pytest.approx(TARGET)
    via = CartesianPose(5.0, -2.0, 1.0)
    end = CartesianPose(0.0, 0.0, 0.0)
    client.move_circular(via, end)
    assert client.get_pose() == end
    client.move_joints([10, 20, 30, 40, 50, 60])
    assert client.get_joints() == pytest.approx((10, 20, 30, 40, 50, 60))
    s = fake.state
    assert s.tool.z == pytest.approx(89.1) and s.work_object.x == 400 and s.speed == (1000.0, 3600.0)
    assert s.zone == (1.0, 0.0, 0.0, 0.0)
    client.disconnect()
    deadline = time.monotonic() + 5
    while fake.commands()[-1:] != [Command.CLOSE] and time.monotonic() < deadline:
        time.sleep(0.005)
    assert fake.commands() == [Command.INFO, Command.SET_TOOL, Command.SET_WORK_OBJECT, Command.SET_SPEED,
                               Command.SET_ZONE, Command.MOVE_LINEAR, Command.GET_POSE, Command.MOVE_CIRCULAR,
                               Command.GET_POSE, Command.MOVE_JOINTS, Command.GET_JOINTS, Command.CLOSE]


@pytest.mark.parametrize("byte_by_byte", [False, True], ids=["whole", "byte-by-byte"])
def test_every_command_round_trips_against_the_fake(byte_by_byte):
    with FakeController(byte_by_byte=byte_by_byte) as fake, \
            AbbClient("127.0.0.1", fake.port, reply_timeout_s=5.0) as client:
        exercise_every_command(client, fake)


def test_exact_reads_reassemble_a_reply_split_anywhere():
    a, b = socket.socketpair()
    reply = struct.pack(">H7f", 1, *TARGET.values())

    def trickle() -> None:
        for chunk in (reply[:1], reply[1:3], reply[3:4], reply[4:17], reply[17:]):
            a.sendall(chunk)
            time.sleep(0.002)
        a.sendall(b"next")

    writer = threading.Thread(target=trickle)
    writer.start()
    try:
        assert _recv_exact(b, len(reply), time.monotonic() + 5) == reply
        assert _recv_exact(b, 4, time.monotonic() + 5) == b"next"  # nothing of the next frame was eaten
    finally:
        writer.join()
        a.close()
        b.close()


def test_close_makes_the_fake_wait_for_a_new_client(fake):
    with AbbClient("127.0.0.1", fake.port) as client:
        client.get_pose()
    with AbbClient("127.0.0.1", fake.port) as again:
        assert again.get_pose() == fake.state.pose
    assert fake.connections == 2


def test_unknown_codes_get_ack_zero(fake):
    with socket.create_connection(("127.0.0.1", fake.port), timeout=5) as sock:
        sock.sendall(struct.pack(">H", 42))
        assert _recv_exact(sock, 2, time.monotonic() + 5) == b"\x00\x00"
        sock.sendall(struct.pack(">H", 9))  # the connection still serves
        assert len(_recv_exact(sock, 30, time.monotonic() + 5)) == 30
    assert fake.commands()[:2] == [None, Command.GET_POSE]


def test_an_unreachable_pose_is_refused_and_the_connection_survives(fake):
    with AbbClient("127.0.0.1", fake.port) as client:
        with pytest.raises(ControllerRefused, match="refused MOVE_LINEAR"):
            client.move_linear(CartesianPose(900.0, 0.0, 0.0))
        assert client.is_connected
        assert client.get_pose() == CartesianPose(0.0, 0.0, 0.0)


def test_a_reply_that_never_comes_times_out_and_closes_the_socket(fake):
    with AbbClient("127.0.0.1", fake.port, reply_timeout_s=0.2) as client:
        fake.stall.set()
        with pytest.raises(ReplyTimeout, match=r"no reply to GET_POSE .* within 0\.2 s") as info:
            client.get_pose()
        assert isinstance(info.value, HardwareError) and isinstance(info.value.__cause__, TimeoutError)
        assert not client.is_connected
        with pytest.raises(ConnectionLost, match="not connected"):
            client.get_pose()
        fake.stall.clear()


def test_a_socket_dropped_mid_move_is_reported_and_not_resent(fake):
    with AbbClient("127.0.0.1", fake.port) as client:
        client.set_speed(100.0, 100.0)
        fake.drop_during_move(1)
        with pytest.raises(ConnectionLost, match=r"during MOVE_LINEAR .* not resent"):
            client.move_linear(TARGET)
        assert not client.is_connected
    assert len(fake.moves) == 1


def test_connecting_to_nothing_is_controller_unreachable():
    with pytest.raises(ControllerUnreachable, match=r"cannot reach the ABB controller at 127\.0\.0\.1:"):
        AbbClient("127.0.0.1", free_port(), connect_timeout_s=0.5).connect()
