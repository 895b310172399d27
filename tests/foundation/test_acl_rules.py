"""The shipped router configuration against the protocol: every queryable of shared/protocol.py has a
rule to be asked and served, and no side-effecting one is open to the "tool" identity. (The rules are
exercised on a real router in test_access_control.py; this keeps them in step with new keys.)"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from edgetrace.shared import protocol

ROUTER = Path(__file__).resolve().parents[2] / "deploy" / "zenoh" / "router.json5"


def _rules() -> dict[str, set[str]]:
    """Each rule's id and the key expressions it names (the file is JSON5: read by pattern)."""
    text = ROUTER.read_text()
    found: dict[str, set[str]] = {}
    for block in re.finditer(r'id: "([^"]+)"(.*?)key_exprs: \[(.*?)\]', text, re.S):
        found[block.group(1)] = set(re.findall(r'"([^"]+)"', block.group(3)))
    return found


def _policies() -> list[tuple[list[str], list[str]]]:
    text = ROUTER.read_text()
    return [(re.findall(r'"([^"]+)"', m.group(1)), re.findall(r'"([^"]+)"', m.group(2)))
            for m in re.finditer(r"rules: \[([^\]]*)\],\s*subjects: \[([^\]]*)\]", text)]


def _key(endpoint: protocol.Endpoint) -> str:
    return re.sub(r"\{[^}]+\}", "*", endpoint.pattern())


QUERYABLES = [e for e in protocol.ENDPOINTS if e.kind == "queryable" and "bench" not in e.pattern()]


@pytest.mark.parametrize("endpoint", QUERYABLES, ids=lambda e: e.pattern())
def test_every_queryable_can_be_asked_and_served(endpoint: protocol.Endpoint) -> None:
    key = _key(endpoint)
    rules = _rules()
    asked = {rule for rule, exprs in rules.items() if key in exprs}
    assert len(asked) >= 2, f"{key} is named by {sorted(asked)} only in {ROUTER}"


def test_no_side_effect_is_open_to_the_tool_identity() -> None:
    rules = _rules()
    tools = {r for names, subjects in _policies() if "tool" in subjects for r in names}
    open_to_tool = set().union(*(rules[r] for r in tools if r in rules))
    effects = {_key(e) for e in QUERYABLES if e.side_effect}
    assert effects and not effects & open_to_tool, sorted(effects & open_to_tool)
