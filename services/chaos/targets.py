"""One fuzz target per request type of the protocol (edgetrace.shared.protocol.ENDPOINTS): the concrete key to
send to and a valid request to mutate.

Side-effecting targets get requests whose valid forms are safe to act on and whose effects show in the
state snapshot: arm motions carry the harness's own lease (so another client's lease id, a run or a stray
lease request is refused); model writes go to models of their own (``chaos-*``), never to the model the
read-only targets predict from; release names a lease that is not held.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import keys, protocol
from edgetrace.shared.bench_messages import TaxelsEcho
from edgetrace.shared.coordinator_messages import RunRequest
from edgetrace.shared.messages import Array, Message
from edgetrace.shared.model_messages import (
    AddLineRequest,
    ImportRequest,
    LabelLineRequest,
    PredictBatchRequest,
    PredictRequest,
    SetReferenceRequest,
)
from edgetrace.shared.rig_messages import (
    ClearRequest,
    Empty,
    LeaseRequest,
    MoveRequest,
    Pose,
    ReleaseRequest,
    StopRequest,
    TapRequest,
    TaxelsRequest,
    UnwindRequest,
)
from edgetrace.shared.sim_messages import SetStimulus

READ_MODEL = "contour"
"""The trained model the read-only model targets use; no fuzz target writes to it."""
POSITIONS = np.linspace(-10.0, 10.0, 11)


@dataclass(frozen=True)
class Context:
    """What the samples refer to on the live stack: the rig, the harness's lease and liveliness key, a tap
    the pins service keeps, and an exported model document."""

    rig: str
    lease_id: str
    alive_key: str
    tap_id: int
    document: bytes


@dataclass(frozen=True)
class Target:
    """A key to fuzz, the valid request mutated for it, and what the endpoint promises."""

    name: str
    key: str
    valid: Message
    endpoint: protocol.Endpoint
    timeout_s: float = 10.0

    @property
    def side_effect(self) -> bool:
        return bool(self.endpoint.side_effect)


def sensor_data() -> tuple[np.ndarray, np.ndarray]:
    """A reference tap and a line of taps across an edge, from the synthetic sensor (254 taxels each)."""
    s = EdgeSensor(noise_px=1.0, seed=5)
    return s.tap(0.0), s.line(POSITIONS, 1.0, 0.0)


def _model_sample(op: keys.ModelOp, ctx: Context) -> tuple[str, Message]:
    reference, line = sensor_data()
    samples: dict[keys.ModelOp, Callable[[], tuple[str, Message]]] = {
        keys.ModelOp.SET_REFERENCE: lambda: ("chaos-ref", SetReferenceRequest(taxels=Array.of(reference))),
        keys.ModelOp.ADD_LINE: lambda: ("chaos-line", AddLineRequest(taxels=Array.of(line),
                                                                     positions_mm=Array.of(POSITIONS))),
        keys.ModelOp.LABEL_LINE: lambda: (READ_MODEL, LabelLineRequest(taxels=Array.of(line),
                                                                       positions_mm=Array.of(POSITIONS))),
        keys.ModelOp.PREDICT: lambda: (READ_MODEL, PredictRequest(taxels=Array.of(line[3]))),
        keys.ModelOp.PREDICT_BATCH: lambda: (READ_MODEL, PredictBatchRequest(taxels=Array.of(line[:4]))),
        keys.ModelOp.INFO: lambda: (READ_MODEL, Empty()),
        keys.ModelOp.EXPORT: lambda: (READ_MODEL, Empty()),
        keys.ModelOp.IMPORT: lambda: ("chaos-import", ImportRequest(document=ctx.document)),
        keys.ModelOp.RESET: lambda: ("chaos-reset", Empty()),
    }
    return samples[op]()


def _arm_sample(op: keys.ArmOp, ctx: Context) -> Message:
    lease = ctx.lease_id
    samples: dict[keys.ArmOp, Callable[[], Message]] = {
        keys.ArmOp.MOVE: lambda: MoveRequest(pose=Pose(x_mm=-6.0, y_mm=-4.0, theta_rad=0.1), lease_id=lease),
        keys.ArmOp.TAP: lambda: TapRequest(pose=Pose(x_mm=-6.0, y_mm=0.0), depth_mm=2.0, lease_id=lease),
        keys.ArmOp.UNWIND: lambda: UnwindRequest(turns=1, lease_id=lease),
        keys.ArmOp.POSE: Empty,
        keys.ArmOp.STOP: lambda: StopRequest(reason="chaos"),
        keys.ArmOp.CLEAR: lambda: ClearRequest(lease_id=lease),
        keys.ArmOp.LEASE: lambda: LeaseRequest(holder="chaos intruder", alive_key=ctx.alive_key),
        keys.ArmOp.RELEASE: lambda: ReleaseRequest(lease_id="0123456789abcdef"),
    }
    return samples[op]()


def target(endpoint: protocol.Endpoint, ctx: Context) -> Target:
    """The fuzz target of one queryable endpoint."""
    op = endpoint.fixed.get("op", "")
    builder = endpoint.builder
    if builder is keys.arm:
        return Target(f"arm/{op}", keys.arm(ctx.rig, op), _arm_sample(keys.ArmOp(op), ctx), endpoint, 30.0)
    if builder is keys.model:
        name, valid = _model_sample(keys.ModelOp(op), ctx)
        return Target(f"model/{op}", keys.model(name, op), valid, endpoint, 30.0)
    if builder is keys.coordinator:
        valid = RunRequest(stimulus="circle", seed=1, settings={"step_mm": 20.0}) if op == "run" else Empty()
        return Target(f"coordinator/{op}", keys.coordinator(ctx.rig, op), valid, endpoint, 30.0)
    simple: dict[Callable[..., str], tuple[str, str, Message]] = {
        keys.tap_taxels: ("pins/taps", keys.tap_taxels(ctx.rig, ctx.tap_id), TaxelsRequest(timeout_s=5.0)),
        keys.neutral: ("pins/neutral", keys.neutral(ctx.rig), Empty()),
        keys.sim_truth: ("sim/truth", keys.sim_truth(ctx.rig), Empty()),
        keys.sim_stimulus: ("sim/stimulus", keys.sim_stimulus(ctx.rig), SetStimulus(stimulus="circle")),
        keys.models_list: ("models/list", keys.models_list(), Empty()),
        keys.bench: ("bench/echo", keys.bench("echo"), TaxelsEcho(taxels=Array.of(sensor_data()[0]))),
    }
    name, key, valid = simple[builder]
    return Target(name, key, valid, endpoint, 30.0)


def targets(ctx: Context) -> list[Target]:
    """A target for every queryable of the protocol that takes a request."""
    return [target(e, ctx) for e in protocol.ENDPOINTS if e.kind == "queryable" and e.request is not None]
