"""A real run on the sim stack (router, model, sim and pins processes) watched by an observer in the test
process: a Foxglove WebSocket client receives its frames, taps and edges live, and its MCAP recording,
read back with the ``mcap`` reader, holds exactly the run record's taps, lines, edges and frames."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from edgetrace.services.coordinator.presets import preset
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.coordinator.runner import Holder, RunOutcome, RunSpec, execute
from edgetrace.services.observe import protowire, topics
from edgetrace.services.observe.observer import Observer
from edgetrace.services.observe.recording import Recording, read
from edgetrace.services.observe.redraw import plot_recording
from edgetrace.services.observe.replay import replay
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.process import stop_all
from edgetrace.shared.router import free_port
from edgetrace.sim.rig import SimSettings

from .foxglove_client import FoxgloveClient

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class Observed:
    outcome: RunOutcome
    client: FoxgloveClient
    recording: Path


def _spawn(endpoint: str, module: str, *args: str, **env: str) -> subprocess.Popen[bytes]:
    full = {**os.environ, **ONE_THREAD, "EDGETRACE_ZENOH_CONNECT": endpoint, "PYTHONUNBUFFERED": "1", **env}
    return subprocess.Popen([sys.executable, "-m", module, *args], env=full, cwd=ROOT)


@pytest.fixture(scope="module")
def observed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Observed]:
    """One short run of the circle, served live and recorded losslessly, with a client connected."""
    tmp = tmp_path_factory.mktemp("observe")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [_spawn(endpoint, "edgetrace.shared.router", "--listen", endpoint)]
    config = BusConfig(connect=(endpoint,), connect_timeout_s=10.0)
    try:
        with Bus(config) as bus:
            bus.wait_alive(["router"], timeout_s=30.0)
            procs += [_spawn(endpoint, "edgetrace.services.model",
                             EDGETRACE_MODEL_STORE_DIR=str(tmp / "models")),
                      _spawn(endpoint, "edgetrace.sim"), _spawn(endpoint, "edgetrace.services.pins")]
            bus.wait_alive(["model", "sim", "pins"], timeout_s=120.0)
            with Observer(bus, "sim", port=free_port(), record=tmp / "run.mcap") as observer:
                client = FoxgloveClient(f"ws://127.0.0.1:{observer.port}")
                assert client.wait_for(lambda: {topics.IMAGE, "/run/tap", "/run/edge", "/run/end"}
                                       <= client.subscribed, timeout_s=30.0), client.error
                spec = RunSpec(policy=preset("improved", step_mm=15.0, taps_per_line=6, max_steps=3),
                               stimulus="circle", seed=1)
                holder = Holder("observe test", bus.announce("run"))
                outcome = execute(bus, spec, tmp / "run", holder)
                assert observer.wait_recorded(1, timeout_s=30.0)
                client.wait_for(lambda: len(client.messages["/run/end"]) == 1, timeout_s=30.0)
                client.close()
        yield Observed(outcome, client, tmp / "run.mcap")
    finally:
        stop_all(reversed(procs), timeout_s=10.0)


def test_a_foxglove_client_receives_the_runs_frames_taps_and_edges_live(observed: Observed) -> None:
    client, record = observed.client, observed.outcome.record
    assert client.error is None and client.subprotocol == "foxglove.sdk.v1"
    assert client.channels[topics.IMAGE]["schemaName"] == "foxglove.RawImage"
    assert client.channels[topics.SCENE]["schemaName"] == "foxglove.SceneUpdate"
    taps = client.json("/run/tap")
    assert [t["tap_id"] for t in taps] == [t.tap_id for t in record.taps]
    assert np.allclose([t["reached"]["x_mm"] for t in taps], [t.reached[0] for t in record.taps])
    edges = client.json("/run/edge")
    assert np.allclose([[e["x_mm"], e["y_mm"]] for e in edges], record.edge_points())
    images = client.messages[topics.IMAGE]
    assert len(images) == len(record.taps) * SimSettings().frames_per_tap
    first = protowire.fields(images[0])
    assert (first[2], first[3], first[4]) == (320, 320, b"mono8") and len(first[6]) == 320 * 320
    assert len(client.messages[topics.TAXELS]) == len(record.taps)
    assert client.json("/run/end")[0]["taps_total"] == len(record.taps)


def test_the_recording_read_back_holds_the_run_record(observed: Observed) -> None:
    record = RunRecord.load(observed.outcome.out_dir)
    rec: Recording = read(observed.recording)
    assert rec.settings == record.settings and rec.start.stimulus == "circle"
    assert [t.tap_id for t in rec.taps] == [t.tap_id for t in record.taps]
    recorded = np.stack([t.taxels.numpy() for t in rec.taps])
    assert np.array_equal(recorded, np.stack([t.taxels for t in record.taps]))
    assert [(t.index, t.r_mm) for t in record.taps if t.r_mm is not None] == [
        (p.index, p.r_mm) for p in rec.predictions.values()]
    assert [(ln.taps, ln.edge_mm, ln.added) for ln in rec.lines] == [
        (ln.taps, ln.edge_mm, ln.added) for ln in record.lines]
    assert np.array_equal(rec.to_record().edge_points(), record.edge_points())
    assert {t.tap_id: len(rec.frames[t.tap_id]) for t in rec.taps} == {
        t.tap_id: SimSettings().frames_per_tap for t in record.taps}
    assert rec.end is not None and rec.end.reason == record.reason
    with observed.recording.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert names[topics.IMAGE] == "foxglove.RawImage" and names[topics.TAXELS] == "foxglove.SceneUpdate"
    assert names["/run/tap"] == "edgetrace.TapDone"


def test_replaying_a_lossless_recording_reproduces_the_taxels_and_the_model(observed: Observed) -> None:
    result = replay(read(observed.recording))
    record = observed.outcome.record
    assert result.reextracted == len(record.taps) and not result.failed
    assert max(result.taxel_diff_px) < 1e-9
    assert result.lines_offered == sum(ln.revision >= 0 for ln in record.lines)
    assert result.lines_added == record.lines_added
    assert result.r_diff_mm and max(map(abs, result.r_diff_mm)) < 1e-6


def test_the_plot_is_redrawn_from_the_recording_alone(observed: Observed, tmp_path: Path) -> None:
    png = plot_recording(observed.recording, tmp_path / "redrawn.png")
    assert png.stat().st_size > 10_000
    again = read(observed.recording).to_record()
    assert np.array_equal(again.tap_points(), observed.outcome.record.tap_points())
