"""The two things the policy drives, as small interfaces, and their implementations.

``Rig.tap(pose)`` presses once and returns the tap's taxels; ``ZenohRig`` does it over the bus (the arm
keys of the sim service or the ABB bridge, then the pins queryable), ``LocalRig`` in process with the
simulator and the pin extractor (offline evaluation, quick experiments). The model is anything with the
OnlineModel / ModelClient operations ``set_reference``, ``add_line`` and ``predict``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from shared import keys
from shared.bus import Bus
from shared.errors import HardwareError
from shared.messages import finite_array
from shared.rig_messages import N_PINS, N_TAXELS, Pose, TapReply, TapRequest, TapTaxels, TaxelsRequest


@dataclass(frozen=True)
class TapSample:
    """One tap as the policy sees it."""

    tap_id: int
    commanded: Pose
    reached: Pose
    taxels: np.ndarray
    pins_found: int
    started_s: float
    ended_s: float


class Rig(Protocol):
    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample: ...


class Prediction(Protocol):
    @property
    def r_mm(self) -> float: ...
    @property
    def phi(self) -> float: ...
    @property
    def r_sd_mm(self) -> float: ...
    @property
    def revision(self) -> int: ...


class LineResult(Protocol):
    @property
    def edge_mm(self) -> float: ...
    @property
    def phi(self) -> float: ...
    @property
    def bracketed(self) -> bool: ...
    @property
    def added(self) -> bool: ...
    @property
    def revision(self) -> int: ...


class Model(Protocol):
    def set_reference(self, taxels: np.ndarray) -> Any: ...

    def add_line(self, taxels: np.ndarray, positions_mm: np.ndarray) -> LineResult: ...

    def predict(self, taxels: np.ndarray) -> Prediction: ...


class ZenohRig:
    """A rig reached over zenoh: ``arm/tap`` on the sim service or ABB bridge, then the pins service."""

    def __init__(self, bus: Bus, rig: str, *, tap_timeout_s: float = 30.0,
                 taxels_timeout_s: float = 10.0) -> None:
        self.bus = bus
        self.rig = keys.check_name(rig, "rig")
        self.tap_timeout_s = tap_timeout_s
        self.taxels_timeout_s = taxels_timeout_s

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        request = TapRequest(pose=pose, depth_mm=depth_mm)
        reply = self.bus.request(keys.arm(self.rig, "tap"), request, TapReply, timeout_s=self.tap_timeout_s)
        taxels = self.bus.request(keys.tap_taxels(self.rig, reply.tap_id),
                                  TaxelsRequest(timeout_s=self.taxels_timeout_s), TapTaxels,
                                  timeout_s=self.taxels_timeout_s + 2.0)
        values = _taxels(taxels, reply.tap_id)
        return TapSample(reply.tap_id, pose, reply.pose, values, taxels.pins_found, reply.started_s,
                         reply.ended_s)


class LocalRig:
    """The simulated rig and the pin extractor in this process (no bus): same taps, no services."""

    def __init__(self, sim_rig: Any, extractor_factory: Any | None = None) -> None:
        if extractor_factory is None:
            from services.pins.extract import TapExtractor

            extractor_factory = TapExtractor
        self.sim = sim_rig
        self.extractor = extractor_factory(sim_rig.neutral().frames[0])
        self._next_id = 0

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        started = time.time()
        sim_tap = self.sim.tap(pose, depth_mm)
        result = self.extractor.extract(sim_tap.frames)
        tap_id, self._next_id = self._next_id, self._next_id + 1
        taxels = np.asarray(result.taxels, dtype=float)
        if taxels.shape != (N_TAXELS,) or not np.all(np.isfinite(taxels)):
            raise HardwareError(f"tap {tap_id}: the extractor gave taxels of shape {taxels.shape} "
                                "or non-finite values")
        return TapSample(tap_id, pose, sim_tap.pose, taxels, int(result.pins_found), started, time.time())


def _taxels(msg: TapTaxels, tap_id: int) -> np.ndarray:
    if msg.tap_id != tap_id:
        raise HardwareError(f"asked the pins service for tap {tap_id}, it answered for tap {msg.tap_id}")
    try:
        return finite_array(msg.taxels, "taxels", shape=(N_TAXELS,))
    except ValueError as exc:
        raise HardwareError(f"tap {tap_id}: {exc} ({N_PINS} pins × dx, dy expected)") from exc
