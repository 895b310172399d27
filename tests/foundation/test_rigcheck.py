"""compose.yaml's rig-check: plain ``docker compose up`` starts no rig, and it says so; with a rig on the
bus it says which and exits 0."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
HELPER = str(Path(__file__).resolve().parent / "stack_services.py")


def _check(router, wait_s: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "edgetrace.services.launcher.rigcheck", "--wait-s", wait_s],
                          env=router.env(), capture_output=True, text=True, timeout=120)


def test_without_a_rig_it_says_plain_up_starts_none_and_fails(router) -> None:
    proc = subprocess.Popen([sys.executable, HELPER, "echo", "pins"], env=router.env())  # not a rig
    router.children.append(proc)
    done = _check(router, "1")
    assert done.returncode == 1
    assert "no rig joined the bus within 1 s: plain 'docker compose up' starts none" in done.stderr
    assert "docker compose --profile sim up" in done.stderr and "docs/compose.md" in done.stderr


def test_with_a_sim_on_the_bus_it_names_it_and_succeeds(router) -> None:
    proc = subprocess.Popen([sys.executable, HELPER, "echo", "sim"], env=router.env())
    router.children.append(proc)
    done = _check(router, "60")
    assert done.returncode == 0, done.stderr
    assert "rig 'sim' is up: the sim service joined the bus" in done.stderr
