"""Everything a request could change on a live stack, as seen from outside the services: the arm's pose,
stop latch, fault and lease holder; the sim's world; the coordinator's status; every model's revision and
size; the bytes of every model file; the run records. Two snapshots compare equal iff nothing changed."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.coordinator_messages import RunStatus
from edgetrace.shared.messages import encode
from edgetrace.shared.model_messages import ModelList
from edgetrace.shared.rig_messages import Empty, PoseReply, Truth


@dataclass(frozen=True)
class Places:
    """Where the stack keeps its files: the model store and the run records."""

    models: Path
    results: Path


def files(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (relative names), so a rewrite with new bytes is seen."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def snapshot(bus: Bus, rig: str, places: Places, timeout_s: float = 10.0) -> dict[str, Any]:
    """The observable state of the stack now (raises a bus error if a service does not answer)."""
    pose = bus.request(keys.arm(rig, "pose"), Empty(), PoseReply, timeout_s=timeout_s)
    truth = bus.request(keys.sim_truth(rig), Empty(), Truth, timeout_s=timeout_s)
    status = bus.request(keys.coordinator(rig, "status"), Empty(), RunStatus, timeout_s=timeout_s)
    listing = bus.request(keys.models_list(), Empty(), ModelList, timeout_s=timeout_s)
    return {
        "arm": encode(pose),
        "sim": hashlib.sha256(encode(truth)).hexdigest(),
        "coordinator": (status.running, status.run_id),
        "models": sorted((m.name, m.revision, m.n_taps) for m in listing.models),
        "problems": sorted(p.file for p in listing.problems),
        "model files": files(places.models),
        "run records": files(places.results),
    }


def changes(before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    """The parts of the state that differ between two snapshots."""
    return [part for part in before if before[part] != after.get(part)]
