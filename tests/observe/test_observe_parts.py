"""The observing parts without processes: run events, the Recorder's listeners, the frame choice, the
protobuf reading of Foxglove images, and a bad recording refused by name."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove.messages import CompressedImage, RawImage, Timestamp

from edgetrace.services.coordinator.events import RunEvents
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.coordinator.recorder import Recorder
from edgetrace.services.coordinator.rig import TapSample
from edgetrace.services.coordinator.trace import Phase
from edgetrace.services.observe import protowire
from edgetrace.services.observe.observer import FrameChoice
from edgetrace.services.observe.recording import _image, read
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.messages import decode, encode
from edgetrace.shared.rig_messages import Pose
from edgetrace.shared.run_events import EdgeDone, PhaseDone, RunEvent


def _sample(tap_id: int) -> TapSample:
    pose = Pose(x_mm=float(tap_id), y_mm=0.0)
    return TapSample(tap_id, pose, pose, np.full(254, 0.5), 127, 1.0, 2.0)


def test_a_run_event_carries_exactly_one_part() -> None:
    with pytest.raises(ValueError, match="exactly one of"):
        RunEvent(run_id="r", seq=0, stamp_s=0.0)
    with pytest.raises(ValueError, match="exactly one of"):
        RunEvent(run_id="r", seq=0, stamp_s=0.0, phase=PhaseDone(phase="line", step=1),
                 edge=EdgeDone(step=1, x_mm=0.0, y_mm=0.0, source="line"))
    event = RunEvent(run_id="r", seq=3, stamp_s=0.0, phase=PhaseDone(phase="line", step=1))
    assert decode(encode(event), RunEvent).kind == "phase"


def test_every_record_entry_becomes_a_numbered_event_and_a_phase_change_is_announced() -> None:
    sent: list[RunEvent] = []
    events = RunEvents(sent.append, "run-1")
    rec = Recorder(RunRecord(settings={}))
    rec.listeners.append(events.on_entry)
    rec.tap(_sample(1), _sample(1).commanded, Phase.REFERENCE, 0)
    rec.tap(_sample(2), _sample(2).commanded, Phase.TRIANGLE, 0)
    rec.tap(_sample(3), _sample(3).commanded, Phase.TRIANGLE, 0)
    rec.prediction(1.5, 0.2, 0.1, 4)
    rec.edge(np.array([1.0, 2.0]), 1, "prediction")
    assert [e.kind for e in sent] == ["phase", "tap", "phase", "tap", "tap", "prediction", "edge"]
    assert [e.seq for e in sent] == list(range(7))
    assert sent[5].prediction is not None and sent[5].prediction.index == 2
    assert sent[5].prediction.r_mm == 1.5


def test_a_failing_listener_is_logged_and_the_record_still_filled(caplog: pytest.LogCaptureFixture) -> None:
    rec = Recorder(RunRecord(settings={}))

    def broken(_kind: str, _entry: object) -> None:
        raise RuntimeError("viewer gone")

    rec.listeners.append(broken)
    rec.tap(_sample(1), _sample(1).commanded, Phase.REFERENCE, 0)
    assert len(rec.record.taps) == 1 and "listener failed on a tap entry" in caplog.text


@pytest.mark.parametrize(("stride", "quality", "why"), [(0, 0, "stride"), (1, 101, "JPEG quality")])
def test_a_bad_frame_choice_is_refused(stride: int, quality: int, why: str) -> None:
    with pytest.raises(ConfigError, match=why):
        FrameChoice(tap_stride=stride, jpeg_quality=quality)


def test_foxglove_images_are_read_back_without_a_protobuf_runtime() -> None:
    image = np.arange(12 * 20, dtype=np.uint8).reshape(12, 20)
    stamp = Timestamp(sec=1_700_000_000, nsec=123)
    raw = RawImage(timestamp=stamp, frame_id="camera", width=20, height=12, encoding="mono8", step=20,
                   data=image.tobytes())
    t, back = _image("foxglove.RawImage", raw.encode())
    assert t == 1_700_000_000_000_000_123 and np.array_equal(back, image)
    png = cv2.imencode(".png", image)[1].tobytes()
    compressed = CompressedImage(timestamp=stamp, data=png, format="png")
    t, back = _image("foxglove.CompressedImage", compressed.encode())
    assert np.array_equal(back, image)
    with pytest.raises(ValueError, match="runs past"):
        protowire.fields(raw.encode()[:-5])


def test_a_file_that_is_not_a_recording_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not an mcap file")
    with pytest.raises(ConfigError, match=r"notes\.mcap is not a readable edgetrace recording"):
        read(bad)
    with pytest.raises(ConfigError, match="no recording at"):
        read(tmp_path / "missing.mcap")


def test_the_shipped_foxglove_layout_is_the_generated_one_and_names_the_observers_topics() -> None:
    from edgetrace.services.observe import layout, topics

    shipped = Path(__file__).resolve().parents[2] / layout.LAYOUT
    assert shipped.read_text() == layout.layout_text(), "run: python -m edgetrace.services.observe.layout"
    text = shipped.read_text()
    for topic in (topics.IMAGE, topics.SCENE, topics.TAXELS, "/run/prediction.r_mm", "/run/phase"):
        assert f'"{topic}' in text
