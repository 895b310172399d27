"""Frames the sim service publishes on ``keys.frames(rig)`` (Frame messages carrying tap id and index)."""

from __future__ import annotations

import queue

from services.pins.source import Captured, FrameSource
from shared import keys
from shared.bus import Bus
from shared.rig_messages import Frame


class ZenohSource(FrameSource):
    """Subscribes to the rig's frame key; frames queue in arrival order until read."""

    def __init__(self, bus: Bus, rig: str) -> None:
        super().__init__()
        self.key = keys.frames(rig)
        self.name = f"zenoh frames on {self.key}"
        self._bus = bus
        self._queue: queue.Queue[Frame] = queue.Queue()
        self._subscribed = False

    def _open(self) -> None:
        if not self._subscribed:
            self._bus.subscribe(self.key, Frame, self._on_frame)
            self._subscribed = True

    def _on_frame(self, _key: str, frame: Frame) -> None:
        if self.is_connected:
            self._queue.put(frame)

    def _read(self, timeout_s: float) -> Captured | None:
        try:
            frame = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        return Captured(frame.image.numpy(), frame.stamp_s, frame.tap_id, frame.index)

    def _close(self) -> None:
        while not self._queue.empty():
            self._queue.get_nowait()
