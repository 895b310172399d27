"""A small Foxglove WebSocket client for tests: it subscribes to every channel the server advertises and
keeps each message it receives, by topic, on a thread of its own. The protocol acknowledges no
subscription, so it sends each one twice: the server's "already subscribed" status to the second shows
the first is in force (``subscribed``), and a test can wait for it before anything is logged.

It offers both names of the protocol, as the Foxglove app does: ``foxglove.websocket.v1`` (the original
ws-protocol name) and ``foxglove.sdk.v1`` — the same protocol renamed; foxglove-sdk's server accepts only
the new name (it answers a client offering only the old one with 400 "Missing expected
sec-websocket-protocol header")."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
from collections import defaultdict
from typing import Any

import websockets

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
_ALREADY = re.compile(r"already subscribed to channel: (\d+)")


class FoxgloveClient:
    """Connects to ``url`` and subscribes to every advertised channel; ``messages[topic]`` are the payloads
    received, ``channels[topic]`` the advertisements. Use ``wait_for`` to wait on a condition."""

    def __init__(self, url: str, subprotocols: tuple[str, ...] = SUBPROTOCOLS) -> None:
        self.url, self.offered = url, subprotocols
        self.server_info: dict[str, Any] = {}
        self.subprotocol: str | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[bytes]] = defaultdict(list)
        self.subscribed: set[str] = set()
        self._by_sub: dict[int, str] = {}
        self._changed = threading.Condition()
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            asyncio.run(self._session())
        except BaseException as exc:
            self.error = exc
            with self._changed:
                self._changed.notify_all()

    async def _session(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with websockets.connect(self.url, subprotocols=list(self.offered), max_size=None) as ws:  # type: ignore[arg-type]
            self.subprotocol = ws.subprotocol
            reader = asyncio.create_task(self._read(ws))
            await self._stop.wait()
            reader.cancel()

    async def _read(self, ws: Any) -> None:
        async for raw in ws:
            if isinstance(raw, bytes):
                self._data(raw)
                continue
            msg = json.loads(raw)
            if msg.get("op") == "serverInfo":
                self.server_info = msg
            elif msg.get("op") == "advertise":
                subs = []
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
                    self._by_sub[ch["id"]] = ch["topic"]
                    subs.append({"id": ch["id"], "channelId": ch["id"]})
                for _ in range(2):
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg.get("op") == "status" and (found := _ALREADY.search(msg.get("message", ""))):
                self.subscribed.add(self._by_sub[int(found.group(1))])
            with self._changed:
                self._changed.notify_all()

    def _data(self, raw: bytes) -> None:
        if raw[0] != MESSAGE_DATA:
            return
        sub, _stamp = struct.unpack_from("<IQ", raw, 1)
        with self._changed:
            self.messages[self._by_sub[sub]].append(raw[13:])
            self._changed.notify_all()

    def wait_for(self, condition: Any, timeout_s: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: self.error is not None or condition(), timeout=timeout_s)

    def json(self, topic: str) -> list[dict[str, Any]]:
        with self._changed:
            return [json.loads(m) for m in self.messages[topic]]

    def close(self) -> None:
        if self._thread.is_alive() and self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=10)
