"""On a real rig the pins service reads the camera itself; told to (EDGETRACE_PINS_PUBLISH_FRAMES=1) it
republishes every frame of a tap on camera/frames, numbered within the tap, so an observer can show and
record them. Off by default, and never for the sim's own frames."""

from __future__ import annotations

import queue
import threading

import numpy as np
import pytest

from edgetrace.services.pins.server import PinsService
from edgetrace.services.pins.settings import PinsSettings, SourceSettings
from edgetrace.services.pins.source import Captured, FrameSource
from edgetrace.shared import keys
from edgetrace.shared.rig_messages import Frame, Pose, TapEvent, TapTaxels, TaxelsRequest

sim_rig = pytest.importorskip("edgetrace.sim.rig")
pytestmark = pytest.mark.integration


class QueueSource(FrameSource):
    """A camera whose frames the test hands over one at a time (no tap id: a camera does not know it)."""

    name = "test camera"

    def __init__(self) -> None:
        super().__init__()
        self.frames: queue.Queue[np.ndarray] = queue.Queue()

    def _open(self) -> None:
        pass

    def _read(self, timeout_s: float) -> Captured | None:
        try:
            return Captured(self.frames.get(timeout=timeout_s), stamp_s=1.0)
        except queue.Empty:
            return None

    def _close(self) -> None:
        pass


def _service(bus, publish: bool, source: str = "usb") -> tuple[PinsService, QueueSource]:
    settings = PinsSettings(source=SourceSettings(source=source), publish_frames=publish)
    service = PinsService(bus, settings, "rig-a")
    camera = QueueSource()
    service.source = camera
    return service, camera


@pytest.fixture(scope="module")
def sim_frames() -> list[np.ndarray]:
    """The frames of one tap on the edge, as a camera would give them (frame 0 out of contact)."""
    with sim_rig.SimRig("circle", seed=2) as rig:
        return list(rig.tap(Pose(x_mm=0.0, y_mm=0.0)).frames)


def test_the_frames_of_a_tap_read_from_its_own_camera_are_republished(router, bus, sim_frames) -> None:
    frames = sim_frames
    got: list[Frame] = []
    done = threading.Condition()

    def on_frame(_key: str, frame: Frame) -> None:
        with done:
            got.append(frame)
            done.notify_all()

    bus.subscribe(keys.frames("rig-a"), Frame, on_frame)
    service, camera = _service(bus, publish=True)
    service.start()
    pose = Pose(x_mm=0.0, y_mm=0.0)
    try:
        service._on_event("", TapEvent(tap_id=7, phase="start", stamp_s=1.0, pose=pose))
        for image in frames:
            camera.frames.put(image)
        with done:
            assert done.wait_for(lambda: len(got) == len(frames), timeout=30.0)
        service._on_event("", TapEvent(tap_id=7, phase="end", stamp_s=2.0, pose=pose))
        assert [(f.tap_id, f.index) for f in got] == [(7, i) for i in range(len(frames))]
        assert all(np.array_equal(f.image.numpy(), image) for f, image in zip(got, frames, strict=True))
        taxels = bus.request(keys.tap_taxels("rig-a", 7), TaxelsRequest(), TapTaxels, timeout_s=20.0)
        assert taxels.frames_used == len(frames)
    finally:
        service.close()


@pytest.mark.parametrize(("publish", "source"), [(False, "usb"), (True, "zenoh")])
def test_no_frame_is_republished_by_default_nor_for_the_sims_frames(bus, publish: bool, source: str) -> None:
    service, _camera = _service(bus, publish=publish, source=source)
    assert service._republish is None
