"""Liveliness tokens with the rig, on a real router: who announces under which rig, waiting for one rig's
services, old-layout tokens left out, and the ``edgetrace status`` table."""

from __future__ import annotations

import pytest

from edgetrace.services.cli_status import format_status
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import RequestTimeout

pytestmark = pytest.mark.integration


def test_rig_services_announce_under_edgetrace_rig_and_tools_rigless(router, bus, monkeypatch) -> None:
    monkeypatch.setenv("EDGETRACE_RIG", "x")
    with Bus(router.config) as other:
        assert other.announce("pins", "i1") == f"{keys.PREFIX}/@alive/x/pins/i1"
        assert other.announce("run", "i2", rig="y") == f"{keys.PREFIX}/@alive/y/run/i2"
        assert other.announce("model", "i3") == f"{keys.PREFIX}/@alive/-/model/i3"
        assert other.announce("lease-tool", "i4") == f"{keys.PREFIX}/@alive/-/lease-tool/i4"
        bus.wait_alive(["pins", "run", "model", "lease-tool"], timeout_s=30.0)
        with Bus(router.config) as asker:  # a fresh session: see Bus.watch_alive's trap
            found = asker.alive()
        assert [(t.rig, t.service) for t in found] == [
            (None, "lease-tool"), (None, "model"), (None, "router"), ("x", "pins"), ("y", "run")]


def test_wait_alive_for_one_rig_counts_that_rig_and_rigless_services_only(router, bus) -> None:
    with Bus(router.config) as other:
        other.announce("pins", rig="x")
        other.announce("model")
        assert bus.wait_alive(["pins", "model"], timeout_s=30.0, rig="x") == {"pins", "model"}
        with pytest.raises(RequestTimeout, match=r"not alive on rig y after 0.5 s: \['pins'\]"):
            bus.wait_alive(["pins", "model"], timeout_s=0.5, rig="y")
        other.announce("pins", rig="y")
        assert bus.wait_alive(["pins"], timeout_s=30.0, rig="y") == {"pins"}


def test_tokens_of_another_layout_are_left_out(router, bus) -> None:
    """A token in the layout before rigs (``@alive/{service}/{instance}``) is neither listed nor waited on."""
    seen: list[keys.AliveKey] = []
    with Bus(router.config) as other:
        other.session.liveliness().declare_token(f"{keys.PREFIX}/@alive/pins/old-1")
        other.session.liveliness().declare_token(f"{keys.PREFIX}/@alive/-/pins/no-rig-1")
        other.announce("coordinator", "new-1", rig="z")
        bus.watch_alive(lambda token, present: seen.append(token) if present else None)
        bus.wait_alive(["coordinator"], timeout_s=30.0, rig="z")
        with Bus(router.config) as asker:
            listed = {t.instance for t in asker.alive() if t.service != "router"}
        assert listed == {"new-1"}
        with pytest.raises(RequestTimeout):
            bus.wait_alive(["pins"], timeout_s=0.5)
    assert "old-1" not in {t.instance for t in seen} and "no-rig-1" not in {t.instance for t in seen}


def test_the_status_table_lists_rigless_services_first_then_each_rig() -> None:
    tokens = [keys.AliveKey("b", "pins", "h-3"), keys.AliveKey(None, "model", "h-1"),
              keys.AliveKey("a", "sim", "h-2"), keys.AliveKey("a", "coordinator", "h-4")]
    lines = format_status(tokens).splitlines()
    assert [line.split() for line in lines[:-1]] == [
        ["rig", "service", "instance"], ["-", "model", "h-1"], ["a", "coordinator", "h-4"],
        ["a", "sim", "h-2"], ["b", "pins", "h-3"]]
    assert lines[-1].startswith("2 rigs: a, b (4 services live")
    assert format_status([]).splitlines()[-1].startswith("0 rigs: none (0 services live")
