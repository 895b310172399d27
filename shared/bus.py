"""The zenoh bus every service uses: session from the environment, request/reply with typed errors,
queryables that always finish their query, lossless publishers, liveliness.

Queryables are guarded (``_Guard``): a side-effecting one (``serve(..., side_effect=True)``) acts only on
an explicit request sent to its exact key, never on a wildcard query or an absent payload; every payload
is bounded (DEFAULT_MAX_BYTES unless the queryable says otherwise) and so is the work each queryable holds
at once (READ_CONCURRENCY, WRITE_CONCURRENCY), so a stray or malicious client gets an error reply, not
a side effect, an allocation or a queue without end.

Zenoh errors are translated into edgetrace.shared.errors at this boundary. Sessions must be closed (an open
one hangs the interpreter at exit): use ``Bus`` as a context manager, or ``run_service``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import socket
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal, TypeVar

import zenoh

from edgetrace.shared import keys
from edgetrace.shared.config import from_env, rig_name
from edgetrace.shared.errors import (
    BusError,
    ConfigError,
    Conflict,
    EdgetraceError,
    MessageError,
    NoResponder,
    RemoteError,
    RequestTimeout,
)
from edgetrace.shared.messages import ErrorReply, Message, check_size, decode, encode

log = logging.getLogger(__name__)
R = TypeVar("R", bound=Message)
Q = TypeVar("Q", bound=Message)

ENV_PREFIX = "EDGETRACE_ZENOH_"

TRANSPORT_MAX_BYTES = 32 << 20
"""Largest message zenoh's transport accepts (``transport/link/rx/max_message_size``, zenoh's default
1 GiB): above every request limit (import, 16.2 MiB) and the largest store file (32 MiB), so a 52 MB
payload is dropped by the transport before any queryable sees it."""

DEFAULT_MAX_BYTES = 1 << 20
"""Largest query payload (1 MiB) a queryable accepts unless its ``serve`` says otherwise; also the default
for subscriptions. Checked on the length before the payload is copied or decoded."""
READ_CONCURRENCY = 16
"""Requests one read-only queryable holds at once (running or waiting for a worker); more are refused."""
WRITE_CONCURRENCY = 2
"""Requests one side-effecting queryable holds at once; its handlers serialise on the state they change."""


@dataclasses.dataclass(frozen=True)
class BusConfig:
    """How to reach the zenoh network (env ``EDGETRACE_ZENOH_*``, set by compose.yaml and the launcher).

    ``config``: a zenoh configuration file (JSON5, passed to zenoh whole: TLS, user/password, access
    control); relative file paths inside it are read relative to the file's folder. ``connect``:
    router endpoints; ``listen``: endpoints to listen on (routers, peers); ``mode``: client, peer or
    router. These three override the file when given; without them the file's values hold, and without a
    file: client mode on tcp/127.0.0.1:7447, listening nowhere. Multicast scouting is always off.
    ``connect_timeout_s``: how long to wait for the router at start (-1 = forever, which services use so
    start order does not matter).
    """

    mode: Literal["client", "peer", "router"] | None = None
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    connect_timeout_s: float = 10.0
    config: Path | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in ("client", "peer", "router"):
            raise ValueError(f"EDGETRACE_ZENOH_MODE must be one of client, peer, router; got {self.mode!r}")
        for endpoint in (*(self.connect or ()), *(self.listen or ())):
            if "/" not in endpoint:
                raise ValueError(f"zenoh endpoints look like tcp/127.0.0.1:7447; got {endpoint!r}")
        if self.mode in (None, "client") and self.connect == ():
            raise ValueError("EDGETRACE_ZENOH_CONNECT must name a router in client mode")

    @classmethod
    def from_env(cls, **overrides: Any) -> BusConfig:
        return from_env(cls, ENV_PREFIX, **overrides)

    def zenoh_config(self) -> zenoh.Config:
        """The zenoh configuration: the file (if any), then this config's settings on top.
        Raises ConfigError naming the file when zenoh refuses it."""
        conf = self._load_file() if self.config is not None else _defaults()
        if self.mode is not None:
            conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if self.connect is not None:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen is not None:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        timeout_ms = -1 if self.connect_timeout_s < 0 else int(self.connect_timeout_s * 1000)
        conf.insert_json5("connect/timeout_ms", json.dumps(timeout_ms))
        conf.insert_json5("transport/link/rx/max_message_size", json.dumps(TRANSPORT_MAX_BYTES))
        return conf

    def describe(self, conf: zenoh.Config) -> str:
        """Where this session goes, in a few words: its mode, endpoints and configuration file."""
        mode = json.loads(conf.get_json("mode")) or "client"
        side = "listen" if mode == "router" else "connect"
        endpoints = ", ".join(json.loads(conf.get_json(f"{side}/endpoints"))) or "no endpoint"
        where = f"{mode} {'on' if side == 'listen' else 'to'} {endpoints}"
        return where + (f" (config {self.config})" if self.config is not None else "")

    def _load_file(self) -> zenoh.Config:
        assert self.config is not None
        path = Path(self.config)
        if not path.is_file():
            raise ConfigError(f"EDGETRACE_ZENOH_CONFIG: {path} is not a file")
        try:
            conf = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise ConfigError(f"zenoh refused the configuration {path}: {_zenoh_message(exc)}") from exc
        for key in _FILE_SETTINGS:
            value = json.loads(conf.get_json(key))
            if isinstance(value, str) and value and not Path(value).is_absolute():
                conf.insert_json5(key, json.dumps(str((path.parent / value).resolve())))
        mode = self.mode or json.loads(conf.get_json("mode"))
        if mode == "client" and not json.loads(conf.get_json("connect/endpoints")) and not self.connect:
            raise ConfigError(
                f"{path} names no router (connect/endpoints) and EDGETRACE_ZENOH_CONNECT is unset"
            )
        return conf


# file paths a zenoh configuration may hold; BusConfig reads relative ones from the config's folder
_FILE_SETTINGS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
    "transport/auth/pubkey/public_key_file",
    "transport/auth/pubkey/private_key_file",
    "transport/auth/pubkey/known_keys_file",
)


def _defaults() -> zenoh.Config:
    """Without a file: a client of the router on this machine's loopback, listening nowhere (zenoh's own
    defaults would listen on every interface in peer and router mode)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps(["tcp/127.0.0.1:7447"]))
    conf.insert_json5("listen/endpoints", "[]")
    return conf


def _zenoh_message(exc: zenoh.ZError) -> str:
    """zenoh's error without the Rust source location it appends."""
    text = str(exc).strip()
    cut = text.rfind(" at /")
    return (text[:cut] if cut > 0 else text).rstrip(".") or type(exc).__name__


def _open_error(where: str, exc: zenoh.ZError) -> str:
    """One line: what could not be opened, zenoh's reason without its source location, what to try."""
    return (f"cannot open a zenoh session ({where}): {_zenoh_message(exc)}; check that the router runs "
            f"there (edgetrace up) and EDGETRACE_ZENOH_CONNECT / EDGETRACE_ZENOH_CONFIG")


def default_instance() -> str:
    host = "".join(c if c.isalnum() or c in "_.-" else "-" for c in socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


def token_rig(service: str, rig: str | None = None) -> str | None:
    """The rig of ``service``'s liveliness token: ``rig`` if given; else EDGETRACE_RIG (the rig the process
    serves, as its keys use) for the rig services of edgetrace.shared.keys.RIG_SERVICES, and none for the
    others."""
    if rig is not None:
        return rig
    return rig_name() if service in keys.RIG_SERVICES else None


def alive_key(service: str, instance: str | None = None, rig: str | None = None) -> str:
    """The key ``Bus.announce(service, instance, rig=rig)`` declares in this process."""
    return keys.alive(service, instance or default_instance(), rig=token_rig(service, rig))


class Bus:
    """A zenoh session with edgetrace's conventions. Use as a context manager."""

    def __init__(self, config: BusConfig | None = None, *, workers: int = 8) -> None:
        self.config = config or BusConfig.from_env()
        conf = self.config.zenoh_config()
        try:
            self.session = zenoh.open(conf)
        except zenoh.ZError as exc:
            raise BusError(_open_error(self.config.describe(conf), exc)) from exc
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="bus")
        self._pools: list[ThreadPoolExecutor] = []
        self._entities: list[Any] = []
        self._closed = False

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except zenoh.ZError:
                log.debug("undeclare failed during close", exc_info=True)
        for pool in (self._executor, *self._pools):
            pool.shutdown(wait=False, cancel_futures=True)
        self.session.close()

    def request(self, key: str, msg: Message, reply_type: type[R], *, timeout_s: float = 5.0) -> R:
        """Query ``key`` with ``msg``; return the decoded reply or raise RemoteError / RequestTimeout /
        NoResponder / MessageError (the reply did not decode)."""
        try:
            replies = list(self.session.get(key, payload=encode(msg), timeout=timeout_s))
        except zenoh.ZError as exc:
            raise BusError(f"query {key} failed: {exc}") from exc
        if not replies:
            raise NoResponder(f"nobody answered {key} (no service, or access control refused it)")
        reply = replies[0]
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply_type)
        if reply.err is None:
            raise BusError(f"{key} sent a reply with neither a result nor an error")
        raise _reply_error(key, reply.err.payload.to_bytes(), timeout_s)

    def serve(self, key: str, request_type: type[Q], handler: Callable[[Q], Message], *,
              side_effect: bool = False, max_bytes: int = DEFAULT_MAX_BYTES,
              concurrency: int | None = None, pool: int | None = None) -> None:
        """Declare a queryable on the concrete ``key``: decode each query as ``request_type``, call
        ``handler`` on a worker thread, and reply (on ``key``) with its result or with an ErrorReply.
        Every query is finished.

        A read-only queryable also answers wildcard queries (``edgetrace/@v1/**``), and a query without
        a payload is the default request (``request_type()``; refused if it has required fields). With
        ``side_effect`` the handler runs only for a query sent to ``key`` itself with a payload (``{}``
        for the defaults); anything else is refused with ``bad_message``. See ``_Guard`` for the size
        (``max_bytes``) and concurrency (``concurrency``, own ``pool``) limits."""
        guard = _Guard(key, side_effect, max_bytes, concurrency, pool, keyed=False)
        self._declare(key, guard, lambda _query: handler, request_type)

    def serve_keyed(self, key: str, request_type: type[Q], handler: Callable[[str, Q], Message], *,
                    side_effect: bool = False, max_bytes: int = DEFAULT_MAX_BYTES,
                    concurrency: int | None = None, pool: int | None = None) -> None:
        """Like ``serve``, for a wildcard ``key`` (``model/*/reset``): the handler also gets the key the
        query was sent to, and replies go on that key. With ``side_effect`` that key must be concrete
        (name one model, one tap), never a wildcard."""
        guard = _Guard(key, side_effect, max_bytes, concurrency, pool, keyed=True)

        def bind(query: zenoh.Query) -> Callable[[Q], Message]:
            sent_to = str(query.key_expr)
            return lambda req: handler(sent_to, req)

        self._declare(key, guard, bind, request_type)

    def _declare(self, key: str, guard: _Guard, bind: Callable[[zenoh.Query], Callable[[Q], Message]],
                 request_type: type[Q]) -> None:
        """Screen each query in zenoh's callback (cheap checks only, no copy of the payload), then run it
        on the queryable's pool or the shared workers, holding one of its concurrency slots."""
        executor = self._executor if guard.pool is None else self._own_pool(key, guard.pool)

        def on_query(query: zenoh.Query) -> None:
            try:
                guard.screen(query)
                guard.enter()
            except EdgetraceError as exc:
                _refuse(query, exc)
                return
            reply_on = str(query.key_expr) if guard.keyed else key
            try:
                executor.submit(self._answer, query, request_type, bind(query), reply_on, guard)
            except RuntimeError:
                guard.leave()
                _refuse(query, BusError(f"{key} is shutting down"))

        self._entities.append(self.session.declare_queryable(key, on_query))

    def _own_pool(self, key: str, workers: int) -> ThreadPoolExecutor:
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"bus-{key.rsplit('/', 2)[-2]}")
        self._pools.append(pool)
        return pool

    def _answer(self, query: zenoh.Query, request_type: type[Q], handler: Callable[[Q], Message],
                reply_on: str, guard: _Guard) -> None:
        try:
            with query:
                try:
                    payload = query.payload.to_bytes() if query.payload else encode(Message())
                    result = handler(decode(payload, request_type))
                    query.reply(reply_on, encode(result))
                except EdgetraceError as exc:
                    log.info("%s refused: %s", query.key_expr, exc)
                    query.reply_err(_error(exc))
                except Exception as exc:
                    log.exception("%s failed", query.key_expr)
                    reply = ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")
                    query.reply_err(encode(reply))
        finally:
            guard.leave()

    def publisher(self, key: str) -> Callable[[Message], None]:
        """A lossless (BLOCK) publisher on ``key``; returns a function that publishes one message."""
        pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._entities.append(pub)
        return lambda msg: pub.put(encode(msg))

    def subscribe(self, key: str, kind: type[Q], callback: Callable[[str, Q], None], *,
                  max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        """Subscribe to ``key``; each sample is decoded as ``kind`` and passed with its key. Samples longer
        than ``max_bytes`` (checked before any copy) or that fail to decode are logged and dropped (a
        publisher cannot be answered)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                check_size(len(sample.payload), max_bytes, kind.__name__)
                msg = decode(sample.payload.to_bytes(), kind)
            except MessageError as exc:
                log.warning("dropped a sample on %s: %s", sample.key_expr, exc)
                return
            try:
                callback(str(sample.key_expr), msg)
            except Exception:
                log.exception("subscriber of %s failed", sample.key_expr)

        self._entities.append(self.session.declare_subscriber(key, on_sample))

    def announce(self, service: str, instance: str | None = None, *, rig: str | None = None) -> str:
        """Declare this process's liveliness token; returns its key. ``rig``: see ``token_rig`` (a rig
        service takes EDGETRACE_RIG unless told; a tool's token is rig-less unless given one)."""
        key = alive_key(service, instance, rig)
        self._entities.append(self.session.liveliness().declare_token(key))
        return key

    def alive(self, timeout_s: float = 2.0) -> list[keys.AliveKey]:
        """Every liveliness token currently declared under the edgetrace prefix, rig-less ones first, then
        by rig, service and instance. Tokens that are not edgetrace's layout are left out."""
        found: set[keys.AliveKey] = set()
        for reply in self.session.liveliness().get(keys.alive_all(), timeout=timeout_s):
            if reply.ok is not None:
                try:
                    found.add(keys.parse_alive(str(reply.ok.key_expr)))
                except EdgetraceError:
                    log.debug("ignored a foreign liveliness token %s", reply.ok.key_expr)
        return sorted(found, key=lambda a: (a.rig or keys.NO_RIG, a.service, a.instance))

    def watch_alive(self, callback: Callable[[keys.AliveKey, bool], None]) -> None:
        """Call ``callback(token, present)`` for every liveliness token already declared and every
        later change (present=False when a process leaves or dies); lives until the bus closes.

        Trap (zenoh 1.10, reproduced): while a watcher exists, ``alive()`` on the same session sometimes
        returns nothing; ask ``alive()`` from another session, or keep the watcher's view."""

        def on_token(sample: zenoh.Sample) -> None:
            try:
                token = keys.parse_alive(str(sample.key_expr))
            except EdgetraceError:
                return
            try:
                callback(token, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness watcher failed on %s", sample.key_expr)

        sub = self.session.liveliness().declare_subscriber(keys.alive_all(), on_token, history=True)
        self._entities.append(sub)

    def wait_alive(self, services: Iterable[str], timeout_s: float = 30.0, *,
                   rig: str | None = None) -> set[str]:
        """Block until every service named has a liveliness token; return them. Raises RequestTimeout.

        ``rig``: only that rig's tokens count, and rig-less ones (the model server serves every rig), so
        ``wait_alive(["sim", "pins", "model"], rig="a")`` waits for what a run on rig a needs; None: any
        rig's token counts."""
        wanted = set(services)
        if rig is not None:
            keys.check_name(rig, "rig")
        present: set[str] = set()
        changed = threading.Condition()

        def on_token(sample: zenoh.Sample) -> None:
            with changed:
                try:
                    token = keys.parse_alive(str(sample.key_expr))
                except EdgetraceError:
                    return
                if sample.kind == zenoh.SampleKind.PUT and (rig is None or token.rig in (None, rig)):
                    present.add(token.service)
                changed.notify_all()

        sub = self.session.liveliness().declare_subscriber(keys.alive_all(), on_token, history=True)
        try:
            with changed:
                if not changed.wait_for(lambda: wanted <= present, timeout=timeout_s):
                    missing = sorted(wanted - present)
                    where = f" on rig {rig}" if rig is not None else ""
                    raise RequestTimeout(f"services not alive{where} after {timeout_s} s: {missing}")
        finally:
            sub.undeclare()
        return wanted


class _Guard:
    """What one queryable accepts before its handler runs, checked in zenoh's callback without copying the
    payload: a side-effecting queryable acts only on a query sent to a concrete key (no ``*``, ``**``,
    ``$*``) carrying a payload; every payload is at most ``max_bytes``; at most ``concurrency`` requests
    are held at once (default: the ``pool`` size, else READ_CONCURRENCY or WRITE_CONCURRENCY), and a
    request beyond that is refused at once as busy (``conflict``) rather than queued without bound.

    ``pool``: the queryable gets its own threads instead of the bus's shared workers, for handlers that
    mostly wait (pins taxels) or must never wait behind others (arm stop)."""

    def __init__(self, key: str, side_effect: bool, max_bytes: int, concurrency: int | None,
                 pool: int | None, *, keyed: bool) -> None:
        limit = concurrency or pool or (WRITE_CONCURRENCY if side_effect else READ_CONCURRENCY)
        if limit < 1 or (pool is not None and pool < 1) or max_bytes < 1:
            raise ValueError(f"{key}: concurrency, pool and max_bytes must be >= 1")
        self.key, self.side_effect, self.max_bytes, self.keyed = key, side_effect, max_bytes, keyed
        self.pool, self.limit = pool, limit
        self._slots = threading.BoundedSemaphore(limit)

    def screen(self, query: zenoh.Query) -> None:
        """Raise MessageError (field ``key`` or ``payload``) if this query must not reach the handler."""
        sent_to = str(query.key_expr)
        payload = query.payload
        if self.side_effect:
            exact = "one concrete key it serves (no wildcard)" if self.keyed else "exactly this key"
            if "*" in sent_to:
                raise MessageError(
                    f"{self.key} changes state, so it acts only on a query sent to {exact}; this query was "
                    f"sent to {sent_to}: send an explicit request to the exact key", field="key")
            if not payload:
                raise MessageError(
                    f"{self.key} changes state, so it acts only on an explicit request; this query to "
                    f"{sent_to} carried no payload: send an explicit request ({{}} for its defaults) to the "
                    f"exact key", field="payload")
        check_size(len(payload) if payload is not None else 0, self.max_bytes, f"a request to {self.key}:")

    def enter(self) -> None:
        """Take a concurrency slot, or raise Conflict (busy) at once."""
        if not self._slots.acquire(blocking=False):
            raise Conflict(f"{self.key} is busy: {self.limit} requests are already in progress; retry later")

    def leave(self) -> None:
        self._slots.release()


def _error(exc: EdgetraceError) -> bytes:
    return encode(ErrorReply(code=exc.code, message=exc.message, field=exc.field))


def _refuse(query: zenoh.Query, exc: EdgetraceError) -> None:
    """Answer ``query`` with ``exc`` from zenoh's callback, without running its handler."""
    log.info("%s refused before its handler: %s", query.key_expr, exc)
    with query:
        query.reply_err(_error(exc))


def _reply_error(key: str, payload: bytes, timeout_s: float) -> BusError:
    try:
        err = decode(payload, ErrorReply)
    except MessageError:
        text = payload.decode("utf-8", "replace")
        if "timeout" in text.lower():
            return RequestTimeout(f"no reply from {key} within {timeout_s} s")
        return BusError(f"{key} replied with an error zenoh gave: {text}")
    return RemoteError(err.code, err.message, field=err.field, key=key)

