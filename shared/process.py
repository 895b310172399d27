"""Ending a child process: terminate (services exit within a second on SIGTERM), then kill if it hangs."""

from __future__ import annotations

import subprocess
from collections.abc import Iterable


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> None:
    """Terminate ``proc`` if it runs and wait; kill it if it has not ended within ``timeout_s``."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def stop_all(procs: Iterable[subprocess.Popen[bytes]], timeout_s: float = 5.0) -> None:
    """``stop`` each, in the order given (pass them reversed to stop the last started first)."""
    for proc in procs:
        stop(proc, timeout_s)
