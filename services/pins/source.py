"""The one small interface every frame source implements (LeRobot-style): connect, read, disconnect,
usable as a context manager. Backends: source_zenoh (the sim's frames), source_usb (a camera through
cv2.VideoCapture), source_replay (a video file or a folder of frames)."""

from __future__ import annotations

import abc
import dataclasses

import numpy as np

from edgetrace.shared.errors import Conflict


@dataclasses.dataclass(frozen=True)
class Captured:
    """One frame: a uint8 H×W image, when it was taken, and its tap and index when the source knows them."""

    image: np.ndarray
    stamp_s: float
    tap_id: int | None = None
    index: int | None = None


class FrameSource(abc.ABC):
    """A stream of frames. ``read`` returns the next one, or None if none came within ``timeout_s``."""

    name = "source"

    def __init__(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def exhausted(self) -> bool:
        """True when no frame will ever come again (the end of a recording)."""
        return False

    def connect(self) -> None:
        if self._connected:
            raise Conflict(f"{self.name} is already connected")
        self._open()
        self._connected = True

    def read(self, timeout_s: float = 1.0) -> Captured | None:
        if not self._connected:
            raise Conflict(f"{self.name} is not connected: call connect() first")
        return self._read(timeout_s)

    def disconnect(self) -> None:
        if self._connected:
            self._connected = False
            self._close()

    def __enter__(self) -> FrameSource:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    @abc.abstractmethod
    def _open(self) -> None: ...

    @abc.abstractmethod
    def _read(self, timeout_s: float) -> Captured | None: ...

    @abc.abstractmethod
    def _close(self) -> None: ...


def to_gray(image: np.ndarray) -> np.ndarray:
    """A camera's BGR (or already gray) frame as uint8 H×W."""
    import cv2

    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image
