"""Frame sources: the USB camera (through a recorded video, the format a camera produces), replay of a
video file or a folder of frames, the shared interface, and settings from the environment."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edgetrace.services.pins.extract import TapExtractor
from edgetrace.services.pins.settings import PinsSettings, SourceSettings
from edgetrace.services.pins.source_replay import ReplaySource
from edgetrace.services.pins.source_usb import UsbSource
from edgetrace.shared.errors import ConfigError, Conflict, HardwareError, NotFound

from .synth import tap_frames

W, H = 640, 480


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    frames, _ = tap_frames(W, H, frames=8, seed=2)
    path = tmp_path_factory.mktemp("rec") / "tap.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (W, H))
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path, frames


def test_usb_source_discards_the_first_frames_and_reads_gray(recording):
    path, frames = recording
    settings = SourceSettings(source="usb", device=str(path), width=W, height=H, discard_frames=2)
    with UsbSource(settings) as cam:
        got = [cam.read() for _ in range(len(frames) - 2)]
        with pytest.raises(HardwareError, match="returned no frame"):
            cam.read()
    images = [g.image for g in got if g is not None]
    assert len(images) == 6 and all(i.shape == (H, W) and i.dtype == np.uint8 for i in images)
    assert np.abs(images[0].astype(int) - frames[2]).mean() < 3.0
    result = TapExtractor(images[0]).extract(images)
    assert result.pins_found == 127 and result.frames_used == 6


def test_usb_source_that_cannot_open_says_which_device():
    with pytest.raises(HardwareError, match="cannot open camera /nonexistent/video9"):
        UsbSource(SourceSettings(source="usb", device="/nonexistent/video9")).connect()


def test_replay_of_a_video_and_of_a_folder(recording, tmp_path):
    path, frames = recording
    with ReplaySource(path) as video:
        got = []
        while (item := video.read()) is not None:
            got.append(item.image)
        assert video.exhausted
    assert len(got) == len(frames)
    for i, f in enumerate(frames[:3]):
        cv2.imwrite(str(tmp_path / f"frame_{i:03d}.png"), f)
    with ReplaySource(tmp_path) as folder:
        read = [folder.read() for _ in range(4)]
    assert read[3] is None
    np.testing.assert_array_equal(read[1].image, frames[1])  # type: ignore[union-attr]


def test_replay_errors_and_the_interface_contract(tmp_path):
    with pytest.raises(NotFound, match="no recording at"):
        ReplaySource(tmp_path / "missing.avi").connect()
    with pytest.raises(NotFound, match="holds no image files"):
        ReplaySource(tmp_path).connect()
    source = ReplaySource(tmp_path)
    with pytest.raises(Conflict, match="not connected"):
        source.read()


def test_settings_come_from_the_environment_and_are_checked():
    s = PinsSettings.from_env({"EDGETRACE_PINS_DETECTOR": "blob", "EDGETRACE_PINS_MIN_PINS": "110",
                               "EDGETRACE_PINS_SOURCE": "usb", "EDGETRACE_PINS_DEVICE": "/dev/video2"})
    assert (s.detect.detector, s.track.min_pins, s.source.source, s.source.device) == ("blob", 110, "usb",
                                                                                       "/dev/video2")
    with pytest.raises(ConfigError, match="EDGETRACE_PINS_DETECTOR must be one of"):
        PinsSettings.from_env({"EDGETRACE_PINS_DETECTOR": "magic"})
    with pytest.raises(ConfigError, match="EDGETRACE_PINS_GATE_PX must be a float"):
        PinsSettings.from_env({"EDGETRACE_PINS_GATE_PX": "wide"})
    with pytest.raises(ConfigError, match="KEEP_TAPS"):
        PinsSettings.from_env({"EDGETRACE_PINS_KEEP_TAPS": "0"})
