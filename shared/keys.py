"""Every zenoh key expression edgetrace uses, built and parsed in this one module.

Layout (``{prefix}`` is ``edgetrace/@v1``):

    {prefix}/rig/{rig}/arm/{move|tap|pose|stop|clear}   queryables of the arm bridge or the sim
    {prefix}/rig/{rig}/arm/{unwind|lease|release}        queryables of the same: unwind, the rig lease
    {prefix}/rig/{rig}/arm/tap_event                     publications: tap start / end
    {prefix}/rig/{rig}/camera/frames                     publications: rendered or captured frames
    {prefix}/rig/{rig}/tactip/taps/{tap_id}              queryable: the 254 taxels of one tap
    {prefix}/rig/{rig}/tactip/neutral                    queryable: recapture the neutral frame
    {prefix}/rig/{rig}/sim/truth                         queryable: ground truth (scoring only)
    {prefix}/rig/{rig}/sim/stimulus                      queryable: load a stimulus into the sim
    {prefix}/model/{model}/{op}                          queryables of the model server
    {prefix}/models/list                                 queryable: every model the server holds
    {prefix}/bench/{name}                                queryable: benchmark echo (edgetrace bench)
    {prefix}/rig/{rig}/coordinator/{run|status}          queryables of the coordinator (start a run, state)
    {prefix}/rig/{rig}/coordinator/progress              publications: one per step of a run
    {prefix}/rig/{rig}/coordinator/events                publications: every entry of a run's record
    {prefix}/@alive/{service}/{instance}                 liveliness tokens
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from shared.errors import InvalidName

PREFIX = "edgetrace/@v1"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")


class ArmOp(StrEnum):
    """Arm-bridge operations (the sim service serves the same)."""

    MOVE = "move"
    TAP = "tap"
    POSE = "pose"
    STOP = "stop"
    CLEAR = "clear"
    UNWIND = "unwind"
    LEASE = "lease"
    RELEASE = "release"


class ModelOp(StrEnum):
    """Model-server operations, one queryable each."""

    SET_REFERENCE = "set_reference"
    ADD_LINE = "add_line"
    LABEL_LINE = "label_line"
    PREDICT = "predict"
    PREDICT_BATCH = "predict_batch"
    INFO = "info"
    EXPORT = "export"
    IMPORT = "import"
    RESET = "reset"


def check_name(value: str, what: str = "name") -> str:
    """Return ``value`` if it is a safe single key segment, else raise InvalidName naming ``what``."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise InvalidName(
            f"{what} must be 1-64 characters of letters, digits, '_', '.', '-' "
            f"(no '/', '*', '$', '@', spaces); got {value!r} instead"
        )
    return value


def arm(rig: str, op: ArmOp | str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/arm/{ArmOp(op).value}"


def tap_events(rig: str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/arm/tap_event"


def frames(rig: str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/camera/frames"


def tap_taxels(rig: str, tap_id: int | str = "*") -> str:
    """Key of one tap's taxels; ``tap_id='*'`` gives the expression the pins service declares."""
    seg = "*" if tap_id == "*" else str(_check_tap_id(tap_id))
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/tactip/taps/{seg}"


def neutral(rig: str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/tactip/neutral"


def sim_truth(rig: str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/sim/truth"


def sim_stimulus(rig: str) -> str:
    """Queryable of the sim: load a stimulus (SetStimulus → Truth)."""
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/sim/stimulus"


def model(name: str, op: ModelOp | str) -> str:
    """Key of one model operation; ``name='*'`` gives the expression the server declares."""
    seg = "*" if name == "*" else check_name(name, "model name")
    return f"{PREFIX}/model/{seg}/{ModelOp(op).value}"


def models_list() -> str:
    return f"{PREFIX}/models/list"


class CoordinatorOp(StrEnum):
    """Coordinator keys: ``run`` and ``status`` are queryables, ``progress`` and ``events`` publications."""

    RUN = "run"
    STATUS = "status"
    PROGRESS = "progress"
    EVENTS = "events"


def coordinator(rig: str, op: CoordinatorOp | str) -> str:
    return f"{PREFIX}/rig/{check_name(rig, 'rig')}/coordinator/{CoordinatorOp(op).value}"


def bench(name: str) -> str:
    """Key of a benchmark echo queryable (``edgetrace bench``, section bus)."""
    return f"{PREFIX}/bench/{check_name(name, 'bench name')}"


def alive(service: str, instance: str = "*") -> str:
    """Liveliness token key; ``instance='*'`` gives a selector for every instance of ``service``."""
    seg = "*" if instance == "*" else check_name(instance, "instance")
    svc = "*" if service == "*" else check_name(service, "service")
    return f"{PREFIX}/@alive/{svc}/{seg}"


def alive_all() -> str:
    return f"{PREFIX}/@alive/**"


@dataclass(frozen=True)
class AliveKey:
    service: str
    instance: str


@dataclass(frozen=True)
class ModelKey:
    name: str
    op: ModelOp


def parse_alive(key: str) -> AliveKey:
    parts = _split(key, f"{PREFIX}/@alive/", 2)
    return AliveKey(check_name(parts[0], "service"), check_name(parts[1], "instance"))


def parse_model(key: str) -> ModelKey:
    parts = _split(key, f"{PREFIX}/model/", 2)
    try:
        op = ModelOp(parts[1])
    except ValueError:
        allowed = [o.value for o in ModelOp]
        raise InvalidName(f"model operation must be one of {allowed}; got {parts[1]!r}") from None
    return ModelKey(check_name(parts[0], "model name"), op)


def parse_tap_taxels(key: str) -> tuple[str, int]:
    """(rig, tap_id) of a ``.../tactip/taps/{tap_id}`` key."""
    parts = _split(key, f"{PREFIX}/rig/", 4)
    if parts[1:3] != ["tactip", "taps"]:
        raise InvalidName(f"not a tap taxels key: {key!r}")
    return check_name(parts[0], "rig"), _check_tap_id(parts[3])


def _check_tap_id(tap_id: int | str) -> int:
    try:
        value = int(tap_id)
    except (TypeError, ValueError):
        raise InvalidName(f"tap_id must be a non-negative integer; got {tap_id!r} instead") from None
    if value < 0 or str(tap_id) != str(value):
        raise InvalidName(f"tap_id must be a non-negative integer; got {tap_id!r} instead")
    return value


def _split(key: str, head: str, count: int) -> list[str]:
    key = str(key)
    if not key.startswith(head):
        raise InvalidName(f"key {key!r} does not start with {head!r}")
    parts = key[len(head):].split("/")
    if len(parts) != count:
        raise InvalidName(f"key {key!r} must have {count} segments after {head!r}; got {len(parts)}")
    return parts
