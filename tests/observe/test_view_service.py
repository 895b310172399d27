"""The view service (``python -m edgetrace.services.observe``, compose's ``view``) as a real process: it
announces itself, serves the Foxglove WebSocket protocol, relays a run's events to a client and records the
run; ``edgetrace view`` refuses options that would do nothing."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from edgetrace.services.cli import main as edgetrace
from edgetrace.services.observe.recording import read
from edgetrace.shared import keys
from edgetrace.shared.messages import Array
from edgetrace.shared.rig_messages import Pose
from edgetrace.shared.router import free_port
from edgetrace.shared.run_events import EdgeDone, RunEnd, RunEvent, RunStart

from .foxglove_client import FoxgloveClient

pytestmark = pytest.mark.integration


def test_the_view_service_relays_events_to_a_client_and_records_the_run(router, bus, tmp_path: Path) -> None:
    port = free_port()
    proc = router.spawn("edgetrace.services.observe", wait_for="view", EDGETRACE_VIEW_PORT=str(port),
                        EDGETRACE_VIEW_RECORD_DIR=str(tmp_path), EDGETRACE_RIG="rig-b")
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        topics = {"/run/start", "/run/edge", "/run/end"}
        assert client.wait_for(lambda: topics <= client.subscribed, timeout_s=30.0), client.error
        publish = bus.publisher(keys.coordinator("rig-b", keys.CoordinatorOp.EVENTS))
        outline = Array.of(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]))
        publish(RunEvent(run_id="run-7", seq=0, stamp_s=1.0, start=RunStart(
            settings={"step_mm": 5.0}, stimulus="triangle", rig="rig-b", start=Pose(x_mm=0.0, y_mm=0.0),
            outline_mm=outline)))
        publish(RunEvent(run_id="run-7", seq=1, stamp_s=2.0, edge=EdgeDone(step=1, x_mm=1.0, y_mm=2.0,
                                                                           source="line")))
        end = RunEnd(completed=False, reason="test", steps=1, taps_total=0, taps_in_model=0, lines_added=0,
                     wall_s=2.0)
        publish(RunEvent(run_id="run-7", seq=2, stamp_s=3.0, end=end))
        assert client.wait_for(lambda: len(client.messages["/run/end"]) == 1, timeout_s=30.0), client.error
        assert client.json("/run/edge") == [{"step": 1, "x_mm": 1.0, "y_mm": 2.0, "source": "line"}]
    finally:
        client.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    recording = read(tmp_path / "run-7.mcap")
    assert recording.start.stimulus == "triangle" and recording.settings == {"step_mm": 5.0}
    assert [(e.x_mm, e.y_mm) for e in recording.edges] == [(1.0, 2.0)]
    assert recording.end is not None and recording.end.reason == "test"


def test_edgetrace_view_that_would_do_nothing_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert edgetrace(["view", "--no-serve"]) == 2
    assert "would do nothing" in capsys.readouterr().err
