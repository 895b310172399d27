"""Frames the sim service publishes on ``keys.frames(rig)`` (Frame messages carrying tap id and index).

Anyone on the bus can publish on that key, so frames are screened in the subscriber before they queue:
a frame that is not uint8 H×W, has a side outside MIN_SIDE_PX…MAX_SIDE_PX, or differs in size from the
neutral frame in force is dropped at once (counted in ``dropped``, logged at most every LOG_EVERY_S), and
at most MAX_QUEUED frames wait for the frame pump, so forged frames cost a check, not the pump's time.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

from edgetrace.services.pins.source import Captured, FrameSource
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.rig_messages import Frame

log = logging.getLogger(__name__)

MIN_SIDE_PX = 32
"""Smallest frame side accepted: 127 pins cannot be told apart in less."""
MAX_SIDE_PX = 2048
"""Largest frame side accepted (the sim renders 320×320, a TacTip camera 640×480)."""
MAX_FRAME_BYTES = MAX_SIDE_PX * MAX_SIDE_PX + 4096
"""Largest frame sample (4.0 MiB): a MAX_SIDE_PX square uint8 image plus framing; checked before decoding."""
MAX_QUEUED = 256
"""Frames waiting for the pump (a sim tap publishes 14 by default, at most 60); more are dropped."""
LOG_EVERY_S = 5.0

Shape = tuple[int, ...]


class ZenohSource(FrameSource):
    """Subscribes to the rig's frame key; frames that pass the screen queue in arrival order until read.
    ``expected_shape`` gives the shape frames must have (the neutral frame's), or None while unknown."""

    def __init__(self, bus: Bus, rig: str, expected_shape: Callable[[], Shape | None] = lambda: None) -> None:
        super().__init__()
        self.key = keys.frames(rig)
        self.name = f"zenoh frames on {self.key}"
        self.dropped = 0
        self._bus = bus
        self._expected = expected_shape
        self._queue: queue.Queue[Frame] = queue.Queue(maxsize=MAX_QUEUED)
        self._subscribed = False
        self._logged_s = float("-inf")
        self._unlogged = 0
        self._count_lock = threading.Lock()

    def _open(self) -> None:
        if not self._subscribed:
            self._bus.subscribe(self.key, Frame, self._on_frame, max_bytes=MAX_FRAME_BYTES)
            self._subscribed = True

    def _on_frame(self, _key: str, frame: Frame) -> None:
        if not self.is_connected:
            return
        problem = self._problem(frame)
        if problem is None:
            try:
                self._queue.put_nowait(frame)
                return
            except queue.Full:
                problem = f"{MAX_QUEUED} frames are already waiting"
        self._drop(frame, problem)

    def _problem(self, frame: Frame) -> str | None:
        """Why ``frame`` is not a usable camera frame, from its header alone; None if it is."""
        image = frame.image
        if image.dtype != "uint8" or len(image.shape) != 2:
            return f"a frame must be uint8 H×W; got {image.dtype} {image.shape}"
        if not all(MIN_SIDE_PX <= side <= MAX_SIDE_PX for side in image.shape):
            return f"a frame's sides must be {MIN_SIDE_PX}…{MAX_SIDE_PX} px; got {image.shape}"
        expected = self._expected()
        if expected is not None and tuple(image.shape) != tuple(expected):
            return f"frame is {image.shape} but the neutral frame is {list(expected)}"
        return None

    def _drop(self, frame: Frame, problem: str) -> None:
        """Count a dropped frame; log the first and then a summary at most every LOG_EVERY_S."""
        now = time.monotonic()
        with self._count_lock:
            self.dropped += 1
            self._unlogged += 1
            if now - self._logged_s < LOG_EVERY_S:
                return
            count, self._unlogged, self._logged_s = self._unlogged, 0, now
        log.warning("dropped %d frame(s) on %s (%d in all); latest: tap %d frame %d: %s", count, self.key,
                    self.dropped, frame.tap_id, frame.index, problem)

    def _read(self, timeout_s: float) -> Captured | None:
        try:
            frame = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        return Captured(frame.image.numpy(), frame.stamp_s, frame.tap_id, frame.index)

    def _close(self) -> None:
        while not self._queue.empty():
            self._queue.get_nowait()
