"""The rig lease in one process: one holder at a time, refusals naming the holder, release, and the lease
freed when the holder's liveliness token goes."""

from __future__ import annotations

import threading

import pytest

from edgetrace.shared import keys
from edgetrace.shared.errors import Conflict, NotFound
from edgetrace.shared.lease import LeaseTable, holder_name

RUN = keys.AliveKey("sim", "run", "host-101")
COORD = keys.AliveKey("sim", "coordinator", "host-202")


def key(token: keys.AliveKey) -> str:
    return token.key


@pytest.fixture
def table() -> LeaseTable:
    ids = iter(f"lease-{i}" for i in range(1, 100))
    t = LeaseTable(token_wait_s=5.0, new_id=lambda: next(ids))
    t.on_alive(RUN, True)
    t.on_alive(COORD, True)
    return t


def test_one_holder_at_a_time_and_a_second_acquire_names_the_first(table):
    lease = table.acquire("edgetrace run@host pid 101", key(RUN))
    assert (lease.lease_id, table.holder) == ("lease-1", "edgetrace run@host pid 101")
    with pytest.raises(Conflict, match="already leased by edgetrace run@host pid 101; one run per rig"):
        table.acquire("coordinator@host pid 202", key(COORD))
    with pytest.raises(Conflict, match="already leased"):
        table.acquire("edgetrace run@host pid 101", key(RUN))  # even the holder: one run per rig
    assert table.held == lease


def test_while_held_motions_need_the_lease_id(table):
    table.check(None, "tap")  # no lease: manual tools go ahead
    lease = table.acquire("coordinator@host pid 202", key(COORD))
    table.check(lease.lease_id, "tap")
    with pytest.raises(Conflict, match="tap refused: the rig is leased by coordinator@host pid 202") as info:
        table.check(None, "tap")
    assert info.value.field == "lease_id"
    with pytest.raises(Conflict, match="move refused: lease 'forged' is not this rig's lease; it is held by"
                                       " coordinator@host pid 202"):
        table.check("forged", "move")


def test_release_needs_the_lease_and_a_released_id_is_refused_afterwards(table):
    lease = table.acquire("coordinator@host pid 202", key(COORD))
    with pytest.raises(Conflict, match="held by coordinator@host pid 202"):
        table.release("forged")
    assert table.release(lease.lease_id) == lease and table.held is None
    with pytest.raises(NotFound, match="no lease is held"):
        table.release(lease.lease_id)
    with pytest.raises(Conflict, match=r"lease 'lease-1' is not held .* acquire a new one"):
        table.check(lease.lease_id, "unwind")
    assert table.acquire("edgetrace run@host pid 101", key(RUN)).lease_id == "lease-2"


def test_the_lease_goes_with_its_holders_token_and_only_with_it(table):
    table.acquire("coordinator@host pid 202", key(COORD))
    table.on_alive(RUN, False)  # someone else leaving changes nothing
    assert table.holder == "coordinator@host pid 202"
    table.on_alive(COORD, False)
    assert table.held is None and table.holder == ""
    table.check(None, "tap")


def test_an_acquire_waits_for_a_token_declared_a_moment_before():
    table = LeaseTable(token_wait_s=30.0)
    late = keys.AliveKey("sim", "run", "host-303")
    got: list[str] = []
    waiter = threading.Thread(target=lambda: got.append(table.acquire("late", key(late)).holder))
    waiter.start()
    table.on_alive(late, True)
    waiter.join(timeout=30.0)
    assert got == ["late"]


def test_an_acquire_without_a_token_is_refused():
    table = LeaseTable(token_wait_s=0.05)
    with pytest.raises(NotFound, match="no liveliness token at edgetrace/@v1/@alive/sim/run/host-1") as info:
        table.acquire("ghost", keys.alive("run", "host-1", rig="sim"))
    assert info.value.field == "alive_key" and table.held is None


def test_holder_names_say_who_and_where():
    name = holder_name("edgetrace run")
    assert name.startswith("edgetrace run@") and " pid " in name
