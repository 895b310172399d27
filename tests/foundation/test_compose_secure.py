"""compose.secure.yaml (the secure override of compose.yaml) and deploy/zenoh/router.json5 agree with the
identities the launcher gives each service, and zenoh accepts the shipped router configuration."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from edgetrace.services.launcher import compose
from edgetrace.services.launcher.compose import DEFAULT_FILE, ROUTER
from edgetrace.services.launcher.secure import IDENTITIES, ROUTER_CONFIG, SERVICE_IDENTITY

ROOT = Path(__file__).resolve().parents[2]
SECURE_FILE = ROOT / "compose.secure.yaml"
MOUNT = "/etc/edgetrace/zenoh"


@pytest.fixture(scope="module")
def override() -> dict[str, Any]:
    return compose.read(SECURE_FILE, env={"EDGETRACE_SECURE_DIR": "/srv/secure"})


def test_the_override_passes_the_compose_schema() -> None:
    assert compose.schema_problems(SECURE_FILE) == []


def test_every_service_mounts_only_its_identity_and_connects_over_tls(override: dict[str, Any]) -> None:
    base = compose.read(DEFAULT_FILE, env={})
    assert set(override["services"]) == set(base["services"])
    for name, spec in override["services"].items():
        if name == ROUTER:
            continue
        env = compose.environment(spec)
        assert env["EDGETRACE_ZENOH_CONNECT"] == "tls/router:7447"
        assert env["EDGETRACE_ZENOH_CONFIG"] == f"{MOUNT}/zenoh.json5"
        assert spec["volumes"] == [f"/srv/secure/{SERVICE_IDENTITY[name]}:{MOUNT}:ro"], name


def test_the_router_runs_the_shipped_config_in_its_folder(override: dict[str, Any]) -> None:
    router = override["services"][ROUTER]
    assert router["command"][:2] == ["-c", f"{MOUNT}/router.json5"]
    assert router["working_dir"] == MOUNT, "router.json5 names its certificate files relative to its folder"
    assert router["volumes"] == [f"/srv/secure/router:{MOUNT}:ro"]
    default = compose.read(SECURE_FILE, env={})
    assert default["services"][ROUTER]["volumes"] == [f"./.edgetrace/secure/router:{MOUNT}:ro"]


def _access_control() -> dict[str, Any]:
    conf = zenoh.Config.from_file(str(ROUTER_CONFIG))
    return dict(json.loads(conf.get_json("access_control")))


def test_zenoh_accepts_the_router_config_and_its_subjects_are_the_identities() -> None:
    acl = _access_control()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["usernames"] for s in acl["subjects"]} == {i: [i] for i in IDENTITIES}
    rules = {r["id"] for r in acl["rules"]}
    used = {r for p in acl["policies"] for r in p["rules"]}
    assert used == rules, "every rule is applied, and every policy names a rule that exists"
    assert set(SERVICE_IDENTITY.values()) <= set(IDENTITIES)


def test_only_the_coordinator_may_write_models_or_drive_the_arm() -> None:
    acl = _access_control()
    rules = {r["id"]: r for r in acl["rules"]}
    writes = {"edgetrace/@v1/model/*/reset", "edgetrace/@v1/model/*/import", "edgetrace/@v1/model/*/add_line",
              "edgetrace/@v1/model/*/set_reference", "edgetrace/@v1/rig/*/arm/tap",
              "edgetrace/@v1/rig/*/arm/move", "edgetrace/@v1/rig/*/arm/stop", "edgetrace/@v1/rig/*/arm/clear",
              "edgetrace/@v1/rig/*/tactip/neutral", "edgetrace/@v1/rig/*/sim/stimulus"}
    askers: dict[str, set[str]] = {key: set() for key in writes}
    for policy in acl["policies"]:
        for rule_id in policy["rules"]:
            rule = rules[rule_id]
            if "query" in rule["messages"] and "ingress" in rule.get("flows", ["ingress"]):
                for key in writes & set(rule["key_exprs"]):
                    askers[key] |= set(policy["subjects"])
    assert askers == {key: {"coordinator"} for key in writes}
    queried = [k for r in acl["rules"] if "query" in r["messages"] and "ingress" in r["flows"]
               for k in r["key_exprs"]]
    over_operations = [k for k in queried if "**" in k or (k.endswith("/*") and "/tactip/taps/" not in k)]
    assert over_operations == [], "a rule on a wildcard over operations would let a wildcard query through"


def test_no_secret_is_shipped() -> None:
    conf = zenoh.Config.from_file(str(ROUTER_CONFIG))
    assert json.loads(conf.get_json("transport/auth/usrpwd/password")) is None
    assert json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")) == "passwords.txt"
    assert not list(Path(ROUTER_CONFIG).parent.glob("*.pem")), "certificates and keys are made by secure init"


def _ingress_subjects(acl: dict[str, Any], message: str) -> dict[str, set[str]]:
    """For each key expression, the identities allowed to send ``message`` on it into the router."""
    rules = {r["id"]: r for r in acl["rules"]}
    found: dict[str, set[str]] = {}
    for policy in acl["policies"]:
        for rule in (rules[r] for r in policy["rules"]):
            if message in rule["messages"] and "ingress" in rule["flows"] and rule["permission"] == "allow":
                for key in rule["key_exprs"]:
                    found.setdefault(key, set()).update(policy["subjects"])
    return found


@pytest.mark.parametrize("message", ["declare_queryable", "reply", "put", "liveliness_token"])
def test_each_key_is_served_or_published_by_one_identity_only(message: str) -> None:
    owners = _ingress_subjects(_access_control(), message)
    shared_keys = {key: who for key, who in owners.items() if len(who) != 1}
    assert owners and shared_keys == {}, "two identities may serve or publish the same key"
    assert all("tool" not in who for who in owners.values()), "the tool identity only asks and listens"
