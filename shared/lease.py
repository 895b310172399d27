"""The rig lease: one run drives a rig at a time, whoever starts it (the coordinator service or the CLI).

The arm server (``edgetrace.shared.arm_server``, both backends) holds at most one lease per rig. A holder
acquires it with a name for people and the key of its own liveliness token; while it is held every move, tap,
unwind and clear must carry its ``lease_id``, and a second acquire is refused at once (Conflict naming the
holder). Stop is always accepted from anyone. The lease ends on release, or when the holder's token goes
(the process died or closed its session): the server watches liveliness. With no lease held, requests
without a lease_id are served as before (manual jogging tools); a request carrying a lease_id that is not
held is refused, so a holder that lost its lease (the arm server restarted) finds out at its next motion.

    with rig_lease(bus, rig, holder_name("edgetrace run"), bus.announce("run", rig=rig)) as lease_id:
        bus.request(keys.arm(rig, ArmOp.TAP), TapRequest(pose=pose, lease_id=lease_id), TapReply)
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.errors import BusError, Conflict, NotFound
from edgetrace.shared.rig_messages import LeaseReply, LeaseRequest, ReleaseRequest

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Lease:
    lease_id: str
    holder: str
    alive_key: str


def holder_name(role: str) -> str:
    """A holder name people can trace to a process: ``"{role}@{host} pid {pid}"``."""
    return f"{role}@{socket.gethostname()} pid {os.getpid()}"


class LeaseTable:
    """At most one lease on one rig, freed on release or when its holder's liveliness token goes.

    ``on_alive`` is the liveliness watcher (``Bus.watch_alive``); an acquire waits up to ``token_wait_s``
    for the holder's token to be seen (it may have been declared a moment before), else is refused."""

    def __init__(self, *, token_wait_s: float = 2.0,
                 new_id: Callable[[], str] = lambda: secrets.token_hex(8)) -> None:
        self.token_wait_s = token_wait_s
        self._new_id = new_id
        self._changed = threading.Condition()
        self._present: set[str] = set()
        self._lease: Lease | None = None

    @property
    def held(self) -> Lease | None:
        with self._changed:
            return self._lease

    @property
    def holder(self) -> str:
        """The holder's name, "" when no lease is held."""
        lease = self.held
        return lease.holder if lease is not None else ""

    def on_alive(self, token: keys.AliveKey, present: bool) -> None:
        """Track liveliness tokens; free the lease when its holder's token goes."""
        key = token.key
        with self._changed:
            if present:
                self._present.add(key)
            else:
                self._present.discard(key)
                if self._lease is not None and self._lease.alive_key == key:
                    log.warning("lease of %s freed: its liveliness token %s went", self._lease.holder, key)
                    self._lease = None
            self._changed.notify_all()

    def acquire(self, holder: str, alive_key: str) -> Lease:
        """Grant the lease to ``holder``, or raise Conflict naming the one who has it (NotFound if the
        holder's liveliness token is not there)."""
        with self._changed:
            self._refuse_if_held()
            if not self._changed.wait_for(lambda: alive_key in self._present, timeout=self.token_wait_s):
                raise NotFound(f"no liveliness token at {alive_key} (waited {self.token_wait_s:g} s): declare"
                               " the holder's own token (Bus.announce) before acquiring the rig's lease",
                               field="alive_key")
            self._refuse_if_held()  # another acquire may have won while this one waited
            self._lease = Lease(self._new_id(), holder, alive_key)
            log.info("lease granted to %s (token %s)", holder, alive_key)
            return self._lease

    def release(self, lease_id: str) -> Lease:
        """End the lease ``lease_id``; Conflict if another holds the rig, NotFound if none does."""
        with self._changed:
            lease = self._lease
            if lease is None:
                raise NotFound(f"lease {lease_id!r} is not held: no lease is held on this rig",
                               field="lease_id")
            if lease.lease_id != lease_id:
                raise Conflict(f"lease {lease_id!r} is not this rig's lease; it is held by {lease.holder}",
                               field="lease_id")
            self._lease = None
            log.info("lease of %s released", lease.holder)
            return lease

    def check(self, lease_id: str | None, what: str) -> None:
        """Raise Conflict unless ``what`` may go ahead: with the lease's id while one is held, or with no
        id while none is (a stale id is refused too)."""
        with self._changed:
            lease = self._lease
        if lease is None:
            if lease_id is not None:
                raise Conflict(f"{what} refused: lease {lease_id!r} is not held (no lease is held on this"
                               " rig; it was released, its holder's token went, or the arm server"
                               " restarted): acquire a new one", field="lease_id")
            return
        if lease_id is None:
            raise Conflict(f"{what} refused: the rig is leased by {lease.holder}; send its lease_id",
                           field="lease_id")
        if lease_id != lease.lease_id:
            raise Conflict(f"{what} refused: lease {lease_id!r} is not this rig's lease; it is held by"
                           f" {lease.holder}", field="lease_id")

    def _refuse_if_held(self) -> None:
        if self._lease is not None:
            raise Conflict(f"the rig is already leased by {self._lease.holder}; one run per rig",
                           field="holder")


@contextmanager
def rig_lease(bus: Bus, rig: str, holder: str, alive_key: str, *, timeout_s: float = 5.0) -> Iterator[str]:
    """Hold ``rig``'s lease for the block; yields the lease_id to carry in every motion request. Raises
    RemoteError (code "conflict", naming the holder) at once if another run holds the rig."""
    grant = bus.request(keys.arm(rig, keys.ArmOp.LEASE), LeaseRequest(holder=holder, alive_key=alive_key),
                        LeaseReply, timeout_s=timeout_s)
    try:
        yield grant.lease_id
    finally:
        try:
            bus.request(keys.arm(rig, keys.ArmOp.RELEASE), ReleaseRequest(lease_id=grant.lease_id),
                        LeaseReply, timeout_s=timeout_s)
        except BusError as exc:
            log.warning("releasing the lease of rig %s failed (%s); it goes with this process's token",
                        rig, exc)
