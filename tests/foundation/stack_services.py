"""Small services the foundation tests control, run as real processes (``python -m`` or by path).

stack_services.py echo NAME       serves test/NAME/{echo,fail,boom,slow} through run_service
stack_services.py crash NAME      logs a line and exits 3 before announcing itself
stack_services.py stubborn NAME   announces itself and ignores SIGTERM (only SIGKILL stops it)
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time

from edgetrace.shared import keys
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import Conflict
from edgetrace.shared.messages import Array, Message, finite_array
from edgetrace.shared.service import run_service

log = logging.getLogger("stack_services")


class EchoRequest(Message):
    values: Array
    text: str = ""
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.values, "values")


class EchoReply(Message):
    values: Array
    text: str
    pid: int


def key(name: str, op: str) -> str:
    return f"{keys.PREFIX}/test/{keys.check_name(name)}/{op}"


def _echo(req: EchoRequest) -> EchoReply:
    time.sleep(req.delay_s)
    return EchoReply(values=req.values, text=req.text, pid=os.getpid())


def _fail(req: EchoRequest) -> EchoReply:
    raise Conflict(f"refused {req.text!r} on purpose", field="text")


def _boom(req: EchoRequest) -> EchoReply:
    raise RuntimeError("an unexpected bug")


def echo(name: str) -> None:
    def setup(bus: Bus) -> None:
        bus.serve(key(name, "echo"), EchoRequest, _echo)
        bus.serve(key(name, "fail"), EchoRequest, _fail)
        bus.serve(key(name, "boom"), EchoRequest, _boom)

    run_service(name, setup)


def crash(name: str) -> None:
    logging.basicConfig(level=logging.INFO)
    log.error("%s cannot start: the flux capacitor is missing", name)
    sys.exit(3)


def stubborn(name: str) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    with Bus(BusConfig.from_env()) as bus:
        bus.announce(name)
        threading.Event().wait()


if __name__ == "__main__":
    mode, service = sys.argv[1], sys.argv[2]
    {"echo": echo, "crash": crash, "stubborn": stubborn}[mode](service)
