"""The rig lease through a real router: the bridge (over the fake controller) and the sim service grant
one lease per rig, refuse other motions and a second run at once naming the holder, always accept a
stop, and free the lease when the holder process is killed with SIGKILL. Over the sim, a trace turning
past the cumulative limit unwinds a turn and goes on."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from edgetrace.shared import keys
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.lease import rig_lease
from edgetrace.shared.messages import Message
from edgetrace.shared.rig_messages import (
    ClearRequest,
    Empty,
    MoveRequest,
    Pose,
    PoseReply,
    StopRequest,
    TapReply,
    TapRequest,
    UnwindRequest,
)

from .conftest import fast_env
from .fake_controller import FakeController

pytestmark = pytest.mark.integration
RIG = "lease-test"
SIM_RIG = "lease-sim"
ROOT = Path(__file__).resolve().parents[2]
HOLDER = Path(__file__).with_name("lease_holder.py")
HERE = Pose(x_mm=-3.0, y_mm=0.0)


def wait_until(condition: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    """Poll ``condition`` until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def refusal(bus, op: str, request: Message, reply_type: type[Message], rig: str = RIG) -> RemoteError:
    with pytest.raises(RemoteError) as info:
        bus.request(keys.arm(rig, op), request, reply_type, timeout_s=10.0)
    return info.value


def holder(router, rig: str) -> tuple[subprocess.Popen[bytes], str]:
    """Start a lease-holder process; return it and the lease id it printed."""
    proc = subprocess.Popen([sys.executable, str(HOLDER), rig], env=router.env(), cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    router.children.append(proc)
    assert proc.stdout is not None
    lease_id = proc.stdout.readline().decode().strip()
    assert lease_id, f"the holder printed no lease id (exit code {proc.poll()})"
    return proc, lease_id


@pytest.fixture
def fake():
    with FakeController() as controller:
        yield controller


def test_one_run_per_rig_and_the_lease_goes_with_a_killed_holder(router, bus, fake):
    router.spawn("edgetrace.services.arm", wait_for="arm", EDGETRACE_RIG=RIG, **fast_env(fake.port))
    proc, lease_id = holder(router, RIG)
    name = f"lease-holder@{socket.gethostname()} pid {proc.pid}"
    assert bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply).holder == name

    token = bus.announce("lease-test")
    with pytest.raises(RemoteError) as second, rig_lease(bus, RIG, "second run", token):
        pytest.fail("a second run must not get the lease")
    assert second.value.code == "conflict" and f"already leased by {name}" in second.value.message

    for op, request, reply_type in [("tap", TapRequest(pose=HERE), TapReply),
                                    ("move", MoveRequest(pose=HERE), PoseReply),
                                    ("unwind", UnwindRequest(turns=1), PoseReply),
                                    ("clear", ClearRequest(), PoseReply),
                                    ("tap", TapRequest(pose=HERE, lease_id="forged"), TapReply)]:
        error = refusal(bus, op, request, reply_type)
        assert (error.code, error.field, name in error.message) == ("conflict", "lease_id", True), (op, error)
    assert fake.moves == []

    stopped = bus.request(keys.arm(RIG, "stop"), StopRequest(reason="bystander"), PoseReply)
    assert stopped.stopped and stopped.holder == name  # a stop is taken from anyone
    held = refusal(bus, "tap", TapRequest(pose=HERE, lease_id=lease_id), TapReply)
    assert "a stop is in force" in held.message

    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert wait_until(lambda: bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply).holder == "")
    stale = refusal(bus, "tap", TapRequest(pose=HERE, lease_id=lease_id), TapReply)
    assert stale.code == "conflict" and "is not held" in stale.message

    # no lease held: manual tools work as before, and a new run gets the lease
    assert bus.request(keys.arm(RIG, "clear"), Empty(), PoseReply).stopped is False
    bus.request(keys.arm(RIG, "tap"), TapRequest(pose=HERE), TapReply)
    with rig_lease(bus, RIG, "lease test run", token) as mine:
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=HERE, lease_id=mine), TapReply)
        assert refusal(bus, "tap", TapRequest(pose=HERE), TapReply).code == "conflict"
    bus.request(keys.arm(RIG, "tap"), TapRequest(pose=HERE), TapReply)
    assert len(fake.moves) == 9


def test_the_sim_leases_and_unwinds_a_trace_past_the_cumulative_limit(router, bus):
    router.spawn("edgetrace.sim", wait_for="sim", EDGETRACE_RIG=SIM_RIG, EDGETRACE_SIM_STIMULUS="none",
                 EDGETRACE_SIM_WIDTH="128", EDGETRACE_SIM_HEIGHT="128", EDGETRACE_SIM_FRAMES_PER_TAP="5")
    token = bus.announce("lease-sim-test")
    tap = keys.arm(SIM_RIG, "tap")
    with rig_lease(bus, SIM_RIG, "sim trace", token) as lease_id:
        for k in range(7):  # 0° … 270° in 45° steps
            pose = Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(45.0 * k))
            bus.request(tap, TapRequest(pose=pose, lease_id=lease_id), TapReply, timeout_s=30.0)
        beyond = Pose(x_mm=0.0, y_mm=0.0, theta_rad=math.radians(315.0))
        error = refusal(bus, "tap", TapRequest(pose=beyond, lease_id=lease_id), TapReply, SIM_RIG)
        assert (error.code, error.field) == ("unsafe", "pose.theta_rad") and "±270°" in error.message
        assert refusal(bus, "unwind", UnwindRequest(turns=-1), PoseReply, SIM_RIG).code == "conflict"

        unwound = bus.request(keys.arm(SIM_RIG, "unwind"), UnwindRequest(turns=-1, lease_id=lease_id),
                              PoseReply, timeout_s=30.0)
        assert math.degrees(unwound.pose.theta_rad) == pytest.approx(270.0 - 360.0, abs=0.5)
        on = Pose(x_mm=0.0, y_mm=0.0, theta_rad=beyond.theta_rad - 2 * math.pi)
        reply = bus.request(tap, TapRequest(pose=on, lease_id=lease_id), TapReply, timeout_s=30.0)
        assert math.degrees(reply.pose.theta_rad) == pytest.approx(-45.0, abs=0.5)
    assert bus.request(keys.arm(SIM_RIG, "pose"), Empty(), PoseReply).holder == ""
