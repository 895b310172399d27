"""The sim service over a real router: arm keys, lossless frames between tap events, truth, stimulus."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import pytest

from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.rig_messages import (
    Empty,
    Frame,
    MoveRequest,
    Pose,
    PoseReply,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
    Truth,
)
from edgetrace.shared.sim_messages import SetStimulus

RIG = "simtest"


def _wait(cond: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


@pytest.mark.integration
def test_sim_service_over_a_router(router: Any, bus: Bus) -> None:
    router.spawn(
        "edgetrace.sim",
        wait_for="sim",
        EDGETRACE_RIG=RIG,
        EDGETRACE_SIM_STIMULUS="circle",
        EDGETRACE_SIM_FRAMES_PER_TAP="7",
    )
    got: list[tuple[str, Any]] = []
    lock = threading.Lock()
    ended: set[int] = set()

    def on_event(_key: str, msg: TapEvent) -> None:
        with lock:
            got.append(("event", msg))
        if msg.phase == "end":
            ended.add(msg.tap_id)

    def on_frame(_key: str, msg: Frame) -> None:
        with lock:
            got.append(("frame", msg))

    bus.subscribe(keys.tap_events(RIG), TapEvent, on_event)
    bus.subscribe(keys.frames(RIG), Frame, on_frame)

    # subscriptions take a moment to reach the router: tap until one whole tap is seen, then start afresh
    for _ in range(50):
        warm = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=30.0, y_mm=0.0)), TapReply)
        if _wait(partial(set.__contains__, ended, warm.tap_id), 0.2):
            break
    with lock:
        got.clear()

    moved = bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=-5.0, y_mm=2.0)), PoseReply)
    assert abs(moved.pose.x_mm + 5.0) < 0.5 and not moved.stopped
    pose = bus.request(keys.arm(RIG, "pose"), Empty(), PoseReply)
    assert pose.pose == moved.pose

    taps = [
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=x, y_mm=0.0)), TapReply, timeout_s=10)
        for x in (0.0, -2.0)
    ]
    assert [t.tap_id for t in taps] == [taps[0].tap_id, taps[0].tap_id + 1]
    assert all(t.frames == 7 and t.ended_s >= t.started_s for t in taps)
    assert _wait(lambda: taps[-1].tap_id in ended, 10)

    def frames_seen() -> int:
        with lock:
            return sum(1 for k, m in got if k == "frame" and m.tap_id in {t.tap_id for t in taps})

    assert _wait(lambda: frames_seen() == 14, 10)
    with lock:
        seq = list(got)
    for tap in taps:
        mine = [(kind, m) for kind, m in seq if m.tap_id == tap.tap_id]
        # zenoh orders samples per key, not across the event and frame keys: the end event says how
        # many frames to expect, and every one of them arrives, in order
        phases = [m.phase for k, m in mine if k == "event"]
        assert phases == ["start", "end"]
        frames = [m for k, m in mine if k == "frame"]
        assert [f.index for f in frames] == list(range(7))
        assert all(f.image.numpy().shape == (320, 320) and f.image.dtype == "uint8" for f in frames)
        assert [m.frames for k, m in mine if k == "event" and m.phase == "end"] == [7]
    first = [m for k, m in seq if k == "frame" and m.tap_id == taps[0].tap_id]
    assert np.abs(first[3].image.numpy().astype(int) - first[0].image.numpy()).mean() > 1.0

    with pytest.raises(RemoteError) as err:
        bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=200.0, y_mm=0.0)), PoseReply)
    assert err.value.code == "unsafe" and err.value.field == "pose.x_mm"

    stopped = bus.request(keys.arm(RIG, "stop"), StopRequest(reason="test"), PoseReply)
    assert stopped.stopped
    with pytest.raises(RemoteError) as err:
        bus.request(keys.arm(RIG, "tap"), TapRequest(pose=Pose(x_mm=0.0, y_mm=0.0)), TapReply)
    assert err.value.code == "unsafe"
    assert not bus.request(keys.arm(RIG, "clear"), Empty(), PoseReply).stopped
    bus.request(keys.arm(RIG, "move"), MoveRequest(pose=Pose(x_mm=0.0, y_mm=0.0)), PoseReply)

    truth = bus.request(keys.sim_truth(RIG), Empty(), Truth)
    assert truth.name == "circle" and truth.outline_mm.numpy().shape[1] == 2
    spec = json.dumps({"name": "tri", "outline_mm": [[0, 0], [40, 0], [0, 30]]})
    assert bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus=spec, seed=3), Truth).name == "tri"
    assert bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="none"), Truth).name == "none"
    with pytest.raises(RemoteError) as err:
        bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus='{"name": "x"}'), Truth)
    assert err.value.code == "bad_config" and err.value.field == "outline_mm"
    with pytest.raises(RemoteError) as err:
        bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="/etc/passwd"), Truth)
    assert err.value.field == "stimulus"
