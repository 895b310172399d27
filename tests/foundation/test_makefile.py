"""The Makefile installs once: a second run with unchanged pyproject.toml/constraints.txt installs nothing."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FAKE_PYTHON = """#!/bin/sh
# stands in for the venv's python: records each install instead of reaching PyPI
echo "$@" >> "$(dirname "$0")/../installs.log"
"""


@pytest.fixture
def project(tmp_path: Path) -> Path:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    for name in ("Makefile", "pyproject.toml", "constraints.txt"):
        shutil.copy(ROOT / name, tmp_path / name)
    fake = tmp_path / ".venv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    fake.write_text(FAKE_PYTHON)
    fake.chmod(0o755)
    return tmp_path


def _make(project: Path, *targets: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", *targets], cwd=project, capture_output=True, text=True, timeout=60, check=True
    )


def _installs(project: Path) -> list[str]:
    log = project / ".venv" / "installs.log"
    return log.read_text().splitlines() if log.exists() else []


def test_install_runs_once_and_again_only_when_the_pins_change(project: Path) -> None:
    _make(project, "install")
    assert _installs(project) == ["-m pip install --disable-pip-version-check -c constraints.txt -e .[dev]"]
    _make(project, "install")
    assert len(_installs(project)) == 1, "a second run must install nothing"
    stamp = project / ".venv" / ".installed"
    later = stamp.stat().st_mtime + 10
    os.utime(project / "constraints.txt", (later, later))
    _make(project, "install")
    assert len(_installs(project)) == 2, "changed constraints must reinstall"


def test_targets_run_the_documented_commands(project: Path) -> None:
    dry = subprocess.run(
        ["make", "-n", "demo", "paper", "up", "down", "test", "lint", "bench"],
        cwd=project,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert (".venv/bin/edgetrace run --stimulus circle --step 5 --taps-per-line 21 --fresh --out results/demo"
            in dry)
    assert ".venv/bin/edgetrace paper --out results/paper" in dry
    assert ".venv/bin/edgetrace up --profile sim" in dry
    assert ".venv/bin/edgetrace down" in dry
    assert ".venv/bin/pytest tests" in dry
    assert ".venv/bin/ruff check" in dry and ".venv/bin/mypy" in dry
    assert ".venv/bin/edgetrace bench --out results/bench" in dry
