"""The mutation engine: seeded and repeatable, every kind of damage it names, and decoders refuse what
must be refused (a wrong v, a non-finite value, an absurd shape, a truncation of a map)."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from edgetrace.services.chaos.fuzz import is_valid
from edgetrace.services.chaos.mutate import Mutator
from edgetrace.shared.messages import Array, encode
from edgetrace.shared.model_messages import PredictRequest
from edgetrace.shared.rig_messages import Empty, MoveRequest, Pose, TapRequest

TAP = TapRequest(pose=Pose(x_mm=1.0, y_mm=2.0, theta_rad=0.1), depth_mm=2.0, lease_id="abc")
PREDICT = PredictRequest(taxels=Array.of(np.linspace(-1.0, 1.0, 254)))


def test_the_same_seed_gives_the_same_mutants_and_another_seed_others() -> None:
    a = Mutator(encode(TAP), 7)
    b = Mutator(encode(TAP), 7)
    c = Mutator(encode(TAP), 8)
    run_a = [a.draw() for _ in range(200)]
    assert run_a == [b.draw() for _ in range(200)]
    assert run_a != [c.draw() for _ in range(200)]
    assert {m.kind for m in run_a} == set(a.kinds)


@pytest.mark.parametrize("kind", ["wrong_v", "huge_shape", "non_map"])
def test_these_kinds_are_always_refused_by_the_decoder(kind: str) -> None:
    mutator = Mutator(encode(PREDICT), 3)
    for _ in range(50):
        mutant = mutator.kinds[kind]()
        assert not is_valid(mutant.payload, PredictRequest, side_effect=False), mutant


def test_a_non_finite_value_is_refused_wherever_it_lands() -> None:
    for message, kind in ((PREDICT, PredictRequest), (TAP, TapRequest)):
        mutator = Mutator(encode(message), 5)
        for _ in range(50):
            mutant = mutator.non_finite()
            assert not is_valid(mutant.payload, kind, side_effect=True), mutant


def test_a_truncated_map_is_refused_and_an_empty_payload_depends_on_the_side_effect() -> None:
    mutator = Mutator(encode(MoveRequest(pose=Pose(x_mm=0.0, y_mm=0.0))), 1)
    for _ in range(50):
        mutant = mutator.truncate()
        if mutant.payload:
            assert not is_valid(mutant.payload, MoveRequest, side_effect=True)
    assert is_valid(b"", Empty, side_effect=False)  # a read-only queryable takes no payload as the default
    assert not is_valid(b"", Empty, side_effect=True)
    assert not is_valid(b"", MoveRequest, side_effect=False)  # required fields: no default request


def test_extra_and_missing_fields_change_only_what_they_say() -> None:
    mutator = Mutator(encode(TAP), 2)
    extra = mutator.extra_field()
    doc = msgspec.msgpack.decode(extra.payload)
    added = extra.detail.split(".")
    holder = doc
    for step in added[:-1]:
        holder = holder[step]
    assert added[-1] in holder
    assert is_valid(extra.payload, TapRequest, side_effect=True)  # unknown fields are ignored (Versions)
    missing = Mutator(encode(TAP), 4).missing_field()
    gone = msgspec.msgpack.decode(missing.payload)
    for step in missing.detail.split(".")[:-1]:
        gone = gone[step]
    assert missing.detail.split(".")[-1] not in gone
