"""A USB TacTip camera through cv2.VideoCapture: device index or path, resolution, a one-frame buffer
(so a read is the newest frame), and the first frames after opening thrown away while the camera settles."""

from __future__ import annotations

import time

import cv2

from edgetrace.services.pins.settings import SourceSettings
from edgetrace.services.pins.source import Captured, FrameSource, to_gray
from edgetrace.shared.errors import HardwareError


class UsbSource(FrameSource):
    """``device`` "0", "1", … opens that camera index; anything else is a path (a /dev node or a file)."""

    def __init__(self, settings: SourceSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or SourceSettings(source="usb")
        self.name = f"camera {self.settings.device}"
        self._cap: cv2.VideoCapture | None = None

    def _open(self) -> None:
        s = self.settings
        target: int | str = int(s.device) if s.device.isdigit() else s.device
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            raise HardwareError(f"cannot open {self.name} (EDGETRACE_PINS_DEVICE={s.device!r})",
                                field="device")
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, s.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, s.height)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._cap = cap
        for _ in range(s.discard_frames):
            self._grab()

    def _grab(self) -> Captured:
        assert self._cap is not None
        ok, image = self._cap.read()
        stamp = time.time()
        if not ok or image is None:
            raise HardwareError(f"{self.name} returned no frame (unplugged, or the end of a recording?)",
                                field="device")
        return Captured(to_gray(image), stamp)

    def _read(self, timeout_s: float) -> Captured | None:
        return self._grab()

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
