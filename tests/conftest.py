"""Fixtures shared by every test: a real zenoh router on loopback and real service processes."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.config import rig_name
from edgetrace.shared.process import stop
from edgetrace.shared.router import free_port

ROOT = Path(__file__).resolve().parent.parent
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class Router:
    endpoint: str
    process: subprocess.Popen[bytes]
    children: list[subprocess.Popen[bytes]] = field(default_factory=list)

    @property
    def config(self) -> BusConfig:
        return BusConfig(connect=(self.endpoint,), connect_timeout_s=10.0)

    def env(self, **extra: str) -> dict[str, str]:
        """Environment for a service process that should join this router."""
        env = {**os.environ, **ONE_THREAD, "EDGETRACE_ZENOH_CONNECT": self.endpoint, "PYTHONUNBUFFERED": "1"}
        env.update(extra)
        return env

    def spawn(
        self, module: str, *args: str, wait_for: str | None = None, **env: str
    ) -> subprocess.Popen[bytes]:
        """Start ``python -m module`` joined to this router; with ``wait_for``, block until that
        service's liveliness token appears on the process's rig (EDGETRACE_RIG, or rig-less)."""
        full = self.env(**env)
        proc = subprocess.Popen([sys.executable, "-m", module, *args], env=full, cwd=ROOT)
        self.children.append(proc)
        if wait_for:
            with Bus(self.config) as bus:
                bus.wait_alive([wait_for], timeout_s=60.0, rig=rig_name(full))
        return proc


def _stop(proc: subprocess.Popen[bytes]) -> None:
    stop(proc)


@pytest.fixture(autouse=True)
def edgetrace_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Each test's own launcher folder (stack state files, volumes, stack logs): nothing a test starts
    writes into the checkout's .edgetrace/ or runs/, where 'make up' and 'make demo' keep theirs."""
    home = tmp_path_factory.mktemp("edgetrace-home")
    monkeypatch.setenv("EDGETRACE_HOME", str(home))
    return home


@pytest.fixture
def router() -> Iterator[Router]:
    """A Python zenoh router on a free loopback port, and cleanup of every process spawned through it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "edgetrace.shared.router", "--listen", endpoint], cwd=ROOT)
    r = Router(endpoint, proc)
    try:
        with Bus(r.config) as bus:
            bus.wait_alive(["router"], timeout_s=30.0)
        yield r
    finally:
        for child in reversed(r.children):
            _stop(child)
        _stop(proc)


@pytest.fixture
def bus(router: Router) -> Iterator[Bus]:
    """A client session of the test process on the router."""
    with Bus(router.config) as b:
        yield b
