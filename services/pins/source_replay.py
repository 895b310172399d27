"""Recorded taps replayed: a video file (anything cv2.VideoCapture reads) or a folder of image files
(read in name order). Frames carry no tap id; the end of the recording ends the stream."""

from __future__ import annotations

import time
from pathlib import Path

import cv2

from edgetrace.services.pins.source import Captured, FrameSource, to_gray
from edgetrace.shared.errors import HardwareError, NotFound

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")


class ReplaySource(FrameSource):
    """Frames of ``path`` one by one; ``exhausted`` once the last has been read."""

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        self.name = f"replay of {self.path}"
        self._files: list[Path] = []
        self._next = 0
        self._cap: cv2.VideoCapture | None = None
        self._done = False

    @property
    def exhausted(self) -> bool:
        return self._done

    def _open(self) -> None:
        if not self.path.exists():
            raise NotFound(f"no recording at {self.path}", field="device")
        self._done, self._next = False, 0
        if self.path.is_dir():
            self._files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise NotFound(f"{self.path} holds no image files ({', '.join(IMAGE_SUFFIXES)})",
                               field="device")
            return
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise HardwareError(f"cannot read {self.path} as a video", field="device")

    def _read(self, timeout_s: float) -> Captured | None:
        if self._done:
            return None
        image = self._read_file() if self._cap is None else self._read_video()
        if image is None:
            self._done = True
            return None
        return Captured(to_gray(image), time.time())

    def _read_file(self) -> cv2.typing.MatLike | None:
        if self._next >= len(self._files):
            return None
        path = self._files[self._next]
        self._next += 1
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise HardwareError(f"{path} is not a readable image", field="device")
        return image

    def _read_video(self) -> cv2.typing.MatLike | None:
        assert self._cap is not None
        ok, image = self._cap.read()
        return image if ok else None

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
