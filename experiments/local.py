"""Runs in this process: the simulated rig and the pin extractor behind the Rig interface, the model as
an OnlineModel, the same driver and policy as the coordinator service (no bus, no services)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from edgetrace.services.coordinator.driver import ContourFollower, Progress
from edgetrace.services.coordinator.presets import Policy
from edgetrace.services.coordinator.record import RunRecord
from edgetrace.services.coordinator.rig import TapSample
from edgetrace.services.coordinator.runner import RunOutcome, write_outputs
from edgetrace.services.model.online import OnlineModel
from edgetrace.services.pins.extract import TapExtractor
from edgetrace.shared.errors import HardwareError
from edgetrace.shared.rig_messages import Pose
from edgetrace.sim.rig import SimRig
from edgetrace.sim.sensor import SensorProfile
from edgetrace.sim.stimuli import Stimulus, load


class LocalRig:
    """The simulated rig and the pin extractor in this process: the same taps as through the services."""

    def __init__(self, sim_rig: SimRig,
                 extractor_factory: Callable[[np.ndarray], TapExtractor] = TapExtractor) -> None:
        self.sim = sim_rig
        self.extractor = extractor_factory(sim_rig.neutral().frames[0])
        self._next_id = 0

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        started = time.time()
        sim_tap = self.sim.tap(pose, depth_mm)
        result = self.extractor.extract(sim_tap.frames)
        tap_id, self._next_id = self._next_id, self._next_id + 1
        taxels = np.asarray(result.taxels, dtype=float)
        if taxels.ndim != 1 or not np.all(np.isfinite(taxels)):
            raise HardwareError(f"tap {tap_id}: the extractor gave taxels of shape {taxels.shape} "
                                "or non-finite values")
        return TapSample(tap_id, pose, sim_tap.pose, taxels, int(result.pins_found), started, time.time())

    def unwind(self, turns: int) -> None:
        """Nothing to do: the in-process simulator has no cable to wind (the sim service's arm does
        enforce the rotation limits)."""


def run_local(stimulus: str | Stimulus, policy: Policy, seed: int, out_dir: str | Path, *,
              sensor: str | SensorProfile | None = None,
              on_progress: Callable[[Progress], None] | None = None) -> RunOutcome:
    """One run of ``policy`` on the simulated ``stimulus`` with ``sensor`` (default: the sim's own);
    scored, and written to ``out_dir``."""
    stim = load(stimulus) if isinstance(stimulus, str) else stimulus
    with SimRig(stim, seed=seed, sensor=sensor) as sim_rig:
        record = RunRecord(settings=policy.as_dict(), seed=seed, stimulus=stim.name, rig="local",
                           model="local", sensor=sim_rig.profile.as_dict())
        follower = ContourFollower(LocalRig(sim_rig), OnlineModel(), policy, record=record,
                                   on_progress=on_progress)
        follower.run()
    return write_outputs(record, np.asarray(stim.outline_mm, dtype=float), out_dir)
