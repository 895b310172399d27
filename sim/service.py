"""The sim service: serves the arm keys exactly as the ABB bridge does, plus the sim-only keys.

    arm/move  MoveRequest → PoseReply     arm/tap   TapRequest → TapReply     arm/pose  Empty → PoseReply
    arm/stop  StopRequest → PoseReply(stopped=True)                           arm/clear Empty → PoseReply
    arm/tap_event  TapEvent start / end (frames = count) / failed
    camera/frames  every Frame of a tap, lossless, between its start and end events
    sim/truth      Empty → Truth          sim/stimulus  SetStimulus → Truth

Requests are served one at a time (a lock around the rig); a stop takes effect at once for every
later motion, until clear.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from shared import keys
from shared.bus import Bus
from shared.config import rig_name
from shared.errors import ConfigError, HardwareError, SafetyError
from shared.messages import Array, Message
from shared.rig_messages import (
    Empty,
    Frame,
    MoveRequest,
    PoseReply,
    StopRequest,
    TapEvent,
    TapReply,
    TapRequest,
    Truth,
)
from shared.sim_messages import SetStimulus
from sim import stimuli
from sim.rig import SimRig, SimSettings, check_pose
from sim.stimuli import Stimulus

log = logging.getLogger(__name__)


def parse_stimulus(text: str) -> Stimulus | None:
    """A stimulus from a request: a built-in name, JSON text, or "none"; file paths are not accepted."""
    spec = text.strip()
    if spec == "none":
        return None
    if spec.startswith("{"):
        return stimuli.from_json(spec, source="stimulus JSON")
    if spec in stimuli.BUILT_IN:
        return stimuli.BUILT_IN[spec]()
    raise ConfigError(
        f"must be a built-in ({', '.join(sorted(stimuli.BUILT_IN))}), a JSON stimulus, or 'none'; "
        f"got {spec[:60]!r}",
        field="stimulus",
    )


class SimService:
    """The arm and sim handlers around one SimRig."""

    def __init__(self, bus: Bus, rig: str, settings: SimSettings) -> None:
        self.rig_name = rig
        self.settings = settings
        self.rig = SimRig(settings.stimulus, seed=settings.seed, settings=settings)
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._next_tap = 1
        self._events = bus.publisher(keys.tap_events(rig))
        self._frames = bus.publisher(keys.frames(rig))
        routes: list[tuple[str, type[Message], Callable]] = [
            (keys.arm(rig, "move"), MoveRequest, self.move),
            (keys.arm(rig, "tap"), TapRequest, self.tap),
            (keys.arm(rig, "pose"), Empty, self.pose),
            (keys.arm(rig, "stop"), StopRequest, self.stop),
            (keys.arm(rig, "clear"), Empty, self.clear),
            (keys.sim_truth(rig), Empty, self.truth),
            (keys.sim_stimulus(rig), SetStimulus, self.set_stimulus),
        ]
        for key, kind, handler in routes:
            bus.serve(key, kind, handler)

    def _check_running(self) -> None:
        if self._stopped.is_set():
            raise SafetyError("a stop is in force; send arm/clear before moving again", field="stopped")

    def _reply(self) -> PoseReply:
        return PoseReply(pose=self.rig.pose, stopped=self._stopped.is_set())

    def move(self, req: MoveRequest) -> PoseReply:
        with self._lock:
            self._check_running()
            self.rig.move(req.pose)
            return self._reply()

    def tap(self, req: TapRequest) -> TapReply:
        with self._lock:
            self._check_running()
            check_pose(req.pose)
            tap_id = self._next_tap
            self._next_tap += 1
            started = time.time()
            self._events(TapEvent(tap_id=tap_id, phase="start", stamp_s=started, pose=req.pose))
            try:
                result = self.rig.tap(req.pose, req.depth_mm)
                for index, image in enumerate(result.frames):
                    frame = Frame(tap_id=tap_id, index=index, stamp_s=time.time(), image=Array.of(image))
                    self._frames(frame)
            except Exception as exc:
                self._events(TapEvent(tap_id=tap_id, phase="failed", stamp_s=time.time(), pose=req.pose))
                if isinstance(exc, SafetyError | HardwareError):
                    raise
                raise HardwareError(f"sim tap {tap_id} failed: {type(exc).__name__}: {exc}") from exc
            ended = time.time()
            count = len(result.frames)
            self._events(TapEvent(tap_id=tap_id, phase="end", stamp_s=ended, pose=result.pose, frames=count))
            return TapReply(tap_id=tap_id, pose=result.pose, started_s=started, ended_s=ended, frames=count)

    def pose(self, _req: Empty) -> PoseReply:
        with self._lock:
            return self._reply()

    def stop(self, req: StopRequest) -> PoseReply:
        self._stopped.set()
        log.warning("stop requested%s", f": {req.reason}" if req.reason else "")
        with self._lock:
            return self._reply()

    def clear(self, _req: Empty) -> PoseReply:
        with self._lock:
            self._stopped.clear()
            return self._reply()

    def truth(self, _req: Empty) -> Truth:
        with self._lock:
            return self.rig.truth()

    def set_stimulus(self, req: SetStimulus) -> Truth:
        stimulus = parse_stimulus(req.stimulus)
        new = SimRig(stimulus, seed=req.seed, settings=self.settings)
        with self._lock:
            old, self.rig = self.rig, new
            old.close()
            log.info("stimulus now %s (seed %d)", stimulus.name if stimulus else "none", req.seed)
            return self.rig.truth()

    def close(self) -> None:
        with self._lock:
            self.rig.close()


def setup(bus: Bus) -> Callable[[], None]:
    """Declare the sim service on ``bus`` (run by ``python -m sim``); returns its closer."""
    service = SimService(bus, rig_name(), SimSettings.from_env())
    log.info("sim serving rig %r with stimulus %s", service.rig_name, service.settings.stimulus)
    return service.close
