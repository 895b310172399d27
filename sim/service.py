"""The sim service: serves the arm keys exactly as the ABB bridge does, plus the sim-only keys.

    arm/move  MoveRequest → PoseReply     arm/tap   TapRequest → TapReply     arm/pose  Empty → PoseReply
    arm/stop  StopRequest → PoseReply(stopped=True)                           arm/clear Empty → PoseReply
    arm/tap_event  TapEvent start / end (frames = count) / failed
    camera/frames  every Frame of a tap, lossless, between its start and end events
    sim/truth      Empty → Truth          sim/stimulus  SetStimulus → Truth (stimulus, seed, sensor)

The sensor is ``EDGETRACE_SIM_SENSOR`` (default, random:SEED or a named profile; edgetrace.sim.sensor) until a
SetStimulus names another; Truth carries the sensor profile in force, so a run records its sensor.

Move, tap, stop, clear and stimulus act only on an explicit request sent to their exact key
(edgetrace.shared.bus).

The arm keys are edgetrace.shared.arm_server's over a SimArm (the ABB bridge serves the same over an AbbArm);
requests are served one at a time (a lock around the rig); a stop takes effect at once for every later
motion, until clear.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from edgetrace.shared import keys
from edgetrace.shared.arm_server import ArmServer
from edgetrace.shared.bus import Bus
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import ConfigError
from edgetrace.shared.rig_messages import (
    Empty,
    Truth,
)
from edgetrace.shared.sim_messages import SET_STIMULUS_MAX_BYTES, SetStimulus
from edgetrace.sim import shapes, stimuli
from edgetrace.sim.rig import SimRig, SimSettings, sensor_profile
from edgetrace.sim.sim_arm import SimArm
from edgetrace.sim.stimuli import Stimulus

log = logging.getLogger(__name__)


def parse_stimulus(text: str) -> Stimulus | None:
    """A stimulus from a request: a built-in name, a procedural one (star:SEED, polygon:SEED, shape:SEED),
    JSON text, or "none"; file paths are not accepted."""
    spec = text.strip()
    if spec == "none":
        return None
    if spec.startswith("{"):
        return stimuli.from_json(spec, source="stimulus JSON")
    if spec in stimuli.BUILT_IN:
        return stimuli.BUILT_IN[spec]()
    if shapes.is_spec(spec):
        return shapes.load(spec)
    raise ConfigError(
        f"must be a built-in ({', '.join(sorted(stimuli.BUILT_IN))}), a procedural star:SEED, polygon:SEED "
        f"or shape:SEED, a JSON stimulus, or 'none'; got {spec[:60]!r}",
        field="stimulus",
    )


def parse_setting(text: str) -> Stimulus | None:
    """The stimulus of ``EDGETRACE_SIM_STIMULUS``: as a request's, or a JSON file's path."""
    spec = text.strip()
    if spec == "none" or spec.startswith("{") or spec in stimuli.BUILT_IN or shapes.is_spec(spec):
        return parse_stimulus(spec)
    return stimuli.load(spec)


class SimService:
    """The simulated arm on the shared arm server, plus the sim-only truth and stimulus keys."""

    def __init__(self, bus: Bus, rig: str, settings: SimSettings) -> None:
        self.rig_name = rig
        self.settings = settings
        self.arm = SimArm(SimRig(parse_setting(settings.stimulus), seed=settings.seed, settings=settings),
                          bus.publisher(keys.frames(rig)))
        ArmServer(self.arm, bus.publisher(keys.tap_events(rig))).declare(bus, rig)
        bus.serve(keys.sim_truth(rig), Empty, self.truth)
        bus.serve(keys.sim_stimulus(rig), SetStimulus, self.set_stimulus, side_effect=True,
                  max_bytes=SET_STIMULUS_MAX_BYTES)

    def truth(self, _req: Empty) -> Truth:
        return self.arm.rig.truth()

    def set_stimulus(self, req: SetStimulus) -> Truth:
        """Load the stimulus (and the sensor, when named) afresh; a bad request changes nothing."""
        stimulus = parse_stimulus(req.stimulus)
        profile = sensor_profile(self.settings, req.sensor) if req.sensor.strip() else self.arm.rig.profile
        rig = self.arm.replace(SimRig(stimulus, seed=req.seed, settings=self.settings, sensor=profile))
        log.info("stimulus now %s (seed %d) on sensor %s", stimulus.name if stimulus else "none", req.seed,
                 profile.name)
        return rig.truth()

    def close(self) -> None:
        self.arm.disconnect()


def setup(bus: Bus) -> Callable[[], None]:
    """Declare the sim service on ``bus`` (run by ``python -m edgetrace.sim``); returns its closer."""
    service = SimService(bus, rig_name(), SimSettings.from_env())
    log.info("sim serving rig %r with stimulus %s", service.rig_name, service.settings.stimulus)
    return service.close
