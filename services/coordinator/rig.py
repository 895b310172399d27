"""The two things the policy drives, as small interfaces, and their implementations.

``Rig.tap(pose)`` presses once and returns the tap's taxels; ``ZenohRig`` does it over the bus (the arm
keys of the sim service or the ABB bridge, then the pins queryable); ``edgetrace.experiments.local.LocalRig``
does it in process. The model is anything with the OnlineModel / ModelClient operations ``set_reference``,
``add_line``, ``label_line`` and ``predict``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from edgetrace.services.model.results import LineLabels, LineResult, Prediction
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import HardwareError
from edgetrace.shared.messages import finite_array
from edgetrace.shared.rig_messages import (
    Pose,
    PoseReply,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    UnwindRequest,
)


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
    """Presses once at a pose and returns what the pins did."""

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample: ...

    def unwind(self, turns: int) -> None:
        """Turn the sensor back by whole turns between taps (θ += 2π·turns), clear of the object."""
        ...


class Model(Protocol):
    """What the driver asks of a model: OnlineModel in process, ModelClient over the bus."""

    def set_reference(self, taxels: np.ndarray, sigma_n: float | None = None) -> object: ...

    def add_line(self, taxels: np.ndarray, positions_mm: np.ndarray,
                 edge_mm: float | None = None) -> LineResult: ...

    def label_line(self, taxels: np.ndarray, positions_mm: np.ndarray, *,
                   predict_within_mm: float | None = None) -> LineLabels: ...

    def predict(self, taxels: np.ndarray) -> Prediction: ...

    def reset(self) -> object:
        """Forget everything, reference included (a trace started again)."""
        ...


class ZenohRig:
    """A rig reached over zenoh: ``arm/tap`` on the sim service or ABB bridge, then the pins service.
    Every motion carries ``lease_id``, the rig lease the run holds (None: the rig is not leased)."""

    def __init__(self, bus: Bus, rig: str, *, lease_id: str | None = None, tap_timeout_s: float = 30.0,
                 taxels_timeout_s: float = 10.0, unwind_timeout_s: float = 90.0) -> None:
        self.bus = bus
        self.rig = keys.check_name(rig, "rig")
        self.lease_id = lease_id
        self.tap_timeout_s = tap_timeout_s
        self.taxels_timeout_s = taxels_timeout_s
        self.unwind_timeout_s = unwind_timeout_s

    def tap(self, pose: Pose, depth_mm: float | None = None) -> TapSample:
        request = TapRequest(pose=pose, depth_mm=depth_mm, lease_id=self.lease_id)
        reply = self.bus.request(keys.arm(self.rig, keys.ArmOp.TAP), request, TapReply,
                                 timeout_s=self.tap_timeout_s)
        taxels = self.bus.request(keys.tap_taxels(self.rig, reply.tap_id),
                                  TaxelsRequest(timeout_s=self.taxels_timeout_s), TapTaxels,
                                  timeout_s=self.taxels_timeout_s + 2.0)
        values = _taxels(taxels, reply.tap_id)
        return TapSample(reply.tap_id, pose, reply.pose, values, taxels.pins_found, reply.started_s,
                         reply.ended_s)

    def unwind(self, turns: int) -> None:
        request = UnwindRequest(turns=turns, lease_id=self.lease_id)
        self.bus.request(keys.arm(self.rig, keys.ArmOp.UNWIND), request, PoseReply,
                         timeout_s=self.unwind_timeout_s)


def _taxels(msg: TapTaxels, tap_id: int) -> np.ndarray:
    if msg.tap_id != tap_id:
        raise HardwareError(f"asked the pins service for tap {tap_id}, it answered for tap {msg.tap_id}")
    try:
        values = finite_array(msg.taxels, "taxels")
    except ValueError as exc:
        raise HardwareError(f"tap {tap_id}: {exc}") from exc
    if values.ndim != 1 or values.size % 2:
        raise HardwareError(f"tap {tap_id}: taxels must be one row of dx then dy per pin; got shape "
                            f"{values.shape} instead")
    return values
