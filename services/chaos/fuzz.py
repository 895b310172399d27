"""Fuzz one queryable of a live stack: send mutated requests through the router and judge each reply.

A mutant the harness itself cannot decode as the endpoint's request type is invalid: it must get a clear
error reply (an ErrorReply with a code other than ``internal`` and a message) within its timeout, and the
stack's state (``edgetrace.services.chaos.state``) must not change. A mutant that decodes is a valid request:
it must get a valid answer or a clear error; on a read-only endpoint it must change nothing either, and on a
side-effecting one its effect is allowed, counted, and taken as the new baseline (at most ``cap`` valid
side-effecting mutants per target are sent, so a fuzz run does not become a long trace).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from edgetrace.services.chaos.mutate import Mutant, Mutator
from edgetrace.services.chaos.state import changes
from edgetrace.services.chaos.targets import Target
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import MessageError
from edgetrace.shared.messages import ErrorReply, Message, decode, encode

log = logging.getLogger(__name__)
Snapshot = Callable[[], dict[str, Any]]
VALID_CAP = 30
"""Valid side-effecting mutants sent per target (the rest are counted as not sent)."""


@dataclass
class FuzzResult:
    """What one target's fuzz gave: messages sent and answered as promised, failures (with examples),
    valid mutants, the valid side-effecting ones not sent, and the sent ones that changed state."""

    target: str
    tried: int = 0
    survived: int = 0
    valid: int = 0
    not_sent: int = 0
    side_effects: int = 0
    changed: set[str] = field(default_factory=set)
    refusals: list[int] = field(default_factory=list)
    slowest_s: float = 0.0
    failures: list[str] = field(default_factory=list)

    @property
    def lost(self) -> int:
        return self.tried - self.survived

    def fail(self, what: str) -> None:
        if len(self.failures) < 5:
            self.failures.append(what)


def is_valid(payload: bytes, kind: type[Message], side_effect: bool) -> bool:
    """Whether the served decoder will accept ``payload`` as ``kind``: an empty payload is the default
    request on a read-only queryable and refused on a side-effecting one (edgetrace.shared.bus.Bus.serve)."""
    if not payload:
        if side_effect:
            return False
        payload = encode(Message())
    try:
        decode(payload, kind)
    except MessageError:
        return False
    return True


def answer(bus: Bus, key: str, payload: bytes | None, timeout_s: float,
           reply_type: type[Message] | None, valid: bool) -> str:
    """Send one query; return "" if it was answered as promised, else what went wrong."""
    try:
        replies = list(bus.session.get(key, payload=payload, timeout=timeout_s))
    except zenoh.ZError as exc:
        return f"the query failed: {exc}"
    if not replies:
        return f"no reply within {timeout_s} s"
    reply = replies[0]
    if reply.ok is not None:
        if not valid:
            return "an invalid request was answered as valid"
        if reply_type is not None:
            try:
                decode(reply.ok.payload.to_bytes(), reply_type)
            except MessageError as exc:
                return f"the reply does not decode: {exc}"
        return ""
    if reply.err is None:
        return "a reply with neither a result nor an error"
    raw = reply.err.payload.to_bytes()
    try:
        err = decode(raw, ErrorReply)
    except MessageError:
        return f"zenoh error instead of a reply: {raw[:80]!r}"
    if err.code == "internal" or not err.message:
        return f"unclear error [{err.code}] {err.message[:120]}"
    return ""


def _timed(result: FuzzResult, bus: Bus, key: str, payload: bytes | None, target: Target, valid: bool) -> str:
    """``answer``, noting the slowest reply of the result."""
    started = time.monotonic()
    problem = answer(bus, key, payload, target.timeout_s, target.endpoint.reply, valid)
    result.slowest_s = max(result.slowest_s, time.monotonic() - started)
    return problem


def fuzz(bus: Bus, target: Target, count: int, seed: int, snapshot: Snapshot,
         restore: Callable[[], None], cap: int = VALID_CAP) -> FuzzResult:
    """Send ``count`` mutants of ``target``'s valid request (seeded) and judge them (see the module)."""
    assert target.endpoint.request is not None
    kind = target.endpoint.request
    mutator = Mutator(encode(target.valid), seed)
    mutants = [mutator.draw() for _ in range(count)]
    judged = [(m, is_valid(m.payload, kind, target.side_effect)) for m in mutants]
    result = FuzzResult(target.name)
    batched = [(m, v) for m, v in judged if not (v and target.side_effect)]
    _batch(bus, target, batched, snapshot, result)
    valid_effects = [m for m, v in judged if v and target.side_effect]
    result.valid = sum(v for _, v in judged)
    result.not_sent = max(len(valid_effects) - cap, 0)
    for mutant in valid_effects[:cap]:
        _one_valid(bus, target, mutant, snapshot, restore, result)
    return result


def _batch(bus: Bus, target: Target, judged: list[tuple[Mutant, bool]], snapshot: Snapshot,
           result: FuzzResult) -> None:
    """Mutants that must change nothing: send them all between two snapshots."""
    if not judged:
        return
    before = snapshot()
    for mutant, valid in judged:
        problem = _timed(result, bus, target.key, mutant.payload, target, valid)
        result.tried += 1
        if problem:
            result.fail(f"{mutant.kind} ({mutant.detail[:60]}): {problem}")
        else:
            result.survived += 1
    after = snapshot()
    if after != before:
        parts = ", ".join(changes(before, after))
        result.fail(f"the state changed ({parts}) under {len(judged)} requests that must change nothing")
        result.survived = 0


def _one_valid(bus: Bus, target: Target, mutant: Mutant, snapshot: Snapshot, restore: Callable[[], None],
               result: FuzzResult) -> None:
    """A valid side-effecting mutant: answered as promised; its effect is counted, then put right."""
    before = snapshot()
    problem = _timed(result, bus, target.key, mutant.payload, target, True)
    result.tried += 1
    if problem:
        result.fail(f"valid {mutant.kind} ({mutant.detail[:60]}): {problem}")
    else:
        result.survived += 1
    after = snapshot()
    if after != before:
        result.side_effects += 1
        result.changed |= set(changes(before, after))
        restore()


def bad_keys(bus: Bus, target: Target, segments: list[str], snapshot: Snapshot) -> FuzzResult:
    """The valid request sent to keys whose variable segment (the model name, the tap id) is replaced by
    each of ``segments``, none of which names anything served: every one must get a clear error, and
    nothing may change."""
    result = FuzzResult(f"{target.name} (bad {target.endpoint.keyed} in the key)")
    parts = target.key.split("/")
    at = len(parts) - (2 if target.endpoint.keyed == "model" else 1)
    payload = encode(target.valid)
    before = snapshot()
    for segment in segments:
        key = "/".join([*parts[:at], segment, *parts[at + 1:]])
        problem = _timed(result, bus, key, payload, target, valid=False)
        result.tried += 1
        if problem:
            result.fail(f"{segment!r}: {problem}")
        else:
            result.survived += 1
    after = snapshot()
    if after != before:
        result.fail(f"the state changed ({', '.join(changes(before, after))}) under requests to bad keys")
        result.survived = 0
    return result


def _refused_as_stray(raw: bytes) -> int:
    """1 if this error reply is a side-effecting queryable refusing a stray (wildcard) query."""
    try:
        err = decode(raw, ErrorReply)
    except MessageError:
        return 0
    return int(err.field == "key" and "changes state" in err.message)


def wildcard(bus: Bus, selector: str, payloads: list[bytes | None], side_effect_keys: set[str],
             snapshot: Snapshot, timeout_s: float = 20.0) -> FuzzResult:
    """Stray queries on ``selector`` (``edgetrace/@v1/**``): every side-effecting key must refuse each,
    and nothing may change."""
    result = FuzzResult(f"wildcard {selector}")
    before = snapshot()
    for payload in payloads:
        result.tried += 1
        acted, refusals = [], 0
        for reply in bus.session.get(selector, payload=payload, timeout=timeout_s,
                                     consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is not None and str(reply.ok.key_expr) in side_effect_keys:
                acted.append(str(reply.ok.key_expr))
            elif reply.err is not None:
                refusals += _refused_as_stray(reply.err.payload.to_bytes())
        result.refusals.append(refusals)
        if acted:
            result.fail(f"side-effecting keys answered a wildcard query: {acted}")
        else:
            result.survived += 1
    if snapshot() != before:
        result.fail("the state changed under wildcard queries")
        result.survived = 0
    return result
