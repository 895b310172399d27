"""``python -m edgetrace.services.observe``: the view service (liveliness "view"), ``edgetrace view`` as a
service: serves the rig's runs over the Foxglove WebSocket protocol and, with a record folder, records
each."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from edgetrace.shared.bus import Bus
from edgetrace.shared.config import from_env, rig_name
from edgetrace.shared.service import run_service


@dataclass(frozen=True)
class ViewSettings:
    """``EDGETRACE_VIEW_*``: where to serve (``port`` 0 = serve nothing), where to record ("" = nowhere:
    one ``<run id>.mcap`` per run otherwise), and which frames (see FrameChoice)."""

    host: str = "127.0.0.1"
    port: int = 8765
    record_dir: str = ""
    frames_every: int = 1
    jpeg: int = 0


def setup(bus: Bus) -> Callable[[], None]:
    from edgetrace.services.observe.observer import FrameChoice, Observer

    s = from_env(ViewSettings, "EDGETRACE_VIEW_")
    observer = Observer(bus, rig_name(), port=s.port or None, host=s.host,
                        record_dir=Path(s.record_dir) if s.record_dir else None,
                        frames=FrameChoice(tap_stride=s.frames_every, jpeg_quality=s.jpeg))
    return observer.close


if __name__ == "__main__":
    run_service("view", setup)
