"""Key expressions: every builder round-trips through its parser; names that would break a key are refused."""

from __future__ import annotations

import pytest

from edgetrace.shared import keys
from edgetrace.shared.errors import InvalidName


@pytest.mark.parametrize("op", list(keys.ModelOp))
def test_model_key_round_trip(op: keys.ModelOp) -> None:
    key = keys.model("circle-1.v2", op)
    assert key.startswith(keys.PREFIX + "/")
    assert keys.parse_model(key) == keys.ModelKey("circle-1.v2", op)


@pytest.mark.parametrize(("rig", "service"), [(None, "model"), (None, "router"), (None, "lease-tool"),
                                            ("a", "pins"), ("irb120", "arm"), ("b.2", "coordinator"),
                                            ("a", "run"), ("a", "lease-tool")])
def test_alive_key_round_trip(rig: str | None, service: str) -> None:
    key = keys.alive(service, "host-42", rig=rig)
    token = keys.parse_alive(key)
    assert token == keys.AliveKey(rig, service, "host-42") and token.key == key
    assert key == f"{keys.PREFIX}/@alive/{rig or '-'}/{service}/host-42"


def test_rig_services_name_their_rig_and_rigless_ones_do_not() -> None:
    for service in keys.RIG_SERVICES:
        with pytest.raises(InvalidName, match=f"{service} serves one rig"):
            keys.alive(service, "host-1")
        with pytest.raises(InvalidName, match="must name the rig"):
            keys.parse_alive(f"{keys.PREFIX}/@alive/-/{service}/host-1")
    for service in keys.RIGLESS_SERVICES:
        with pytest.raises(InvalidName, match=f"{service} serves every rig"):
            keys.alive(service, "host-1", rig="a")
        with pytest.raises(InvalidName, match="serves every rig"):
            keys.parse_alive(f"{keys.PREFIX}/@alive/a/{service}/host-1")


@pytest.mark.parametrize("key", [
    f"{keys.PREFIX}/@alive/model/host-1",  # the layout before tokens carried the rig
    f"{keys.PREFIX}/@alive/a/pins/host-1/x",
    f"{keys.PREFIX}/@alive/*/pins/host-1",
    f"{keys.PREFIX}/@alive/--/pins/host-1",
    f"{keys.PREFIX}/rig/a/pins/host-1",
])
def test_parse_alive_refuses_what_alive_does_not_build(key: str) -> None:
    with pytest.raises(InvalidName):
        keys.parse_alive(key)


@pytest.mark.parametrize("tap_id", [0, 7, 123456])
def test_tap_taxels_key_round_trip(tap_id: int) -> None:
    assert keys.parse_tap_taxels(keys.tap_taxels("rig_a", tap_id)) == ("rig_a", tap_id)


def test_wildcards_only_where_declared() -> None:
    assert keys.tap_taxels("sim").endswith("/tactip/taps/*")
    assert keys.model("*", "predict") == f"{keys.PREFIX}/model/*/predict"
    assert keys.alive("*") == f"{keys.PREFIX}/@alive/-/*/*"
    assert keys.alive("*", rig="a") == f"{keys.PREFIX}/@alive/a/*/*"
    assert keys.alive("pins", rig="*") == f"{keys.PREFIX}/@alive/*/pins/*"


def test_every_rig_key_is_under_its_rig() -> None:
    built = [keys.arm("sim", op) for op in keys.ArmOp] + [
        keys.tap_events("sim"),
        keys.frames("sim"),
        keys.neutral("sim"),
        keys.sim_truth("sim"),
    ]
    assert all(k.startswith(f"{keys.PREFIX}/rig/sim/") for k in built)
    assert len(set(built)) == len(built)


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "@alive", "has space", "x" * 65, "-lead", "a\nb"])
def test_bad_names_are_refused_and_named(bad: str) -> None:
    with pytest.raises(InvalidName, match="rig must be"):
        keys.arm(bad, "move")
    with pytest.raises(InvalidName, match="model name must be"):
        keys.model(bad, "predict")


@pytest.mark.parametrize("bad_op", ["jump", "", "MOVE"])
def test_unknown_operations_are_refused(bad_op: str) -> None:
    with pytest.raises(ValueError):
        keys.arm("sim", bad_op)


@pytest.mark.parametrize(
    "key",
    [
        f"{keys.PREFIX}/model/m/fly",
        f"{keys.PREFIX}/model/m/predict/extra",
        "other/@v1/model/m/predict",
        f"{keys.PREFIX}/model/a*b/predict",
    ],
)
def test_parse_refuses_foreign_keys(key: str) -> None:
    with pytest.raises(InvalidName):
        keys.parse_model(key)


@pytest.mark.parametrize("tap_id", ["-1", "x", "01", " 3"])
def test_tap_ids_must_be_plain_non_negative_integers(tap_id: str) -> None:
    with pytest.raises(InvalidName, match="tap_id"):
        keys.parse_tap_taxels(f"{keys.PREFIX}/rig/sim/tactip/taps/{tap_id}")
