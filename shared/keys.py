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
    {prefix}/@alive/{rig}/{service}/{instance}           liveliness tokens

Liveliness tokens carry the rig, so several rigs can share one router and a tool can tell whose ``pins``
is up: the services that serve or drive one rig (RIG_SERVICES: sim, arm, pins, coordinator, and
``edgetrace run``) announce ``@alive/{rig}/{service}/{instance}``; the rig-less ones (RIGLESS_SERVICES:
the model server, the router; and any tool by default) announce ``@alive/-/{service}/{instance}``.
``-`` (NO_RIG) can never be a rig's name (a name starts with a letter or digit), so the two never meet.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from edgetrace.shared.errors import InvalidName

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


NO_RIG = "-"
"""The rig segment of a rig-less service's liveliness token: never a valid rig name."""
RIG_SERVICES = frozenset({"sim", "arm", "pins", "coordinator", "run"})
"""Services that serve or drive one rig: their tokens must name it."""
RIGLESS_SERVICES = frozenset({"model", "router"})
"""Services that serve every rig: their tokens must not name one."""


def alive(service: str, instance: str = "*", *, rig: str | None = None) -> str:
    """Liveliness token key of ``service`` on ``rig`` (None: rig-less, segment NO_RIG). ``'*'`` in any
    segment gives a selector: ``alive("*", rig="a")`` is every token of rig a. Raises InvalidName for a
    rig service without a rig or a rig-less service with one (a token nobody would look for)."""
    svc = "*" if service == "*" else check_name(service, "service")
    seg = "*" if instance == "*" else check_name(instance, "instance")
    where = NO_RIG if rig is None else "*" if rig == "*" else check_name(rig, "rig")
    if rig != "*":
        _check_rig_of(svc, rig)
    return f"{PREFIX}/@alive/{where}/{svc}/{seg}"


def alive_all() -> str:
    return f"{PREFIX}/@alive/**"


@dataclass(frozen=True)
class AliveKey:
    """One liveliness token: its rig (None for a rig-less service), service and instance."""

    rig: str | None
    service: str
    instance: str

    @property
    def key(self) -> str:
        """The token's key expression (what ``alive`` builds and ``parse_alive`` reads)."""
        return alive(self.service, self.instance, rig=self.rig)


@dataclass(frozen=True)
class ModelKey:
    name: str
    op: ModelOp


def parse_alive(key: str) -> AliveKey:
    """The token of a ``@alive/{rig}/{service}/{instance}`` key; InvalidName for anything else."""
    parts = _split(key, f"{PREFIX}/@alive/", 3)
    rig = None if parts[0] == NO_RIG else check_name(parts[0], "rig")
    service = check_name(parts[1], "service")
    _check_rig_of(service, rig)
    return AliveKey(rig, service, check_name(parts[2], "instance"))


def _check_rig_of(service: str, rig: str | None) -> None:
    """A rig service's token names its rig; a rig-less service's does not."""
    if rig is None and service in RIG_SERVICES:
        raise InvalidName(f"{service} serves one rig: its liveliness token must name the rig "
                          f"(@alive/{{rig}}/{service}/...), not {NO_RIG!r}")
    if rig is not None and service in RIGLESS_SERVICES:
        raise InvalidName(f"{service} serves every rig: its liveliness token has {NO_RIG!r} for the rig "
                          f"(@alive/{NO_RIG}/{service}/...), not {rig!r}")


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
