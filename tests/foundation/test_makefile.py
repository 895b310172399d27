"""The Makefile installs once (a second run with unchanged pyproject.toml/constraints.txt installs nothing),
needs Python 3.11 and says so, and rebuilds a .venv made with another Python."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FAKE_PYTHON = """#!/bin/sh
# stands in for a Python {version}: answers the version check, makes a venv of fake pythons, and records
# each pip install instead of reaching PyPI
case "$1" in
  --version) echo "Python {version}.0" ;;
  -c) [ "{version}" = "3.11" ] ;;
  -m) if [ "$2" = venv ]; then
        mkdir -p "$3/bin"; cp "$0" "$3/bin/python"; echo "venv by {version}" >> "$3/made.log"
      else echo "$@" >> "$(dirname "$0")/../installs.log"; fi ;;
esac
"""


def _fake(path: Path, version: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(FAKE_PYTHON.format(version=version))
    path.chmod(0o755)
    return path


@pytest.fixture
def project(tmp_path: Path) -> Path:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    for name in ("Makefile", "pyproject.toml", "constraints.txt"):
        shutil.copy(ROOT / name, tmp_path / name)
    _fake(tmp_path / "py311", "3.11")
    _fake(tmp_path / ".venv" / "bin" / "python", "3.11")
    return tmp_path


def _make(project: Path, *targets: str, python: str = "py311", check: bool = True,
          ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["make", f"PYTHON={project / python}", *targets], cwd=project, capture_output=True,
                          text=True, timeout=60, check=check)


def _installs(project: Path) -> list[str]:
    log = project / ".venv" / "installs.log"
    return log.read_text().splitlines() if log.exists() else []


def test_install_runs_once_and_again_only_when_the_pins_change(project: Path) -> None:
    _make(project, "install")
    assert _installs(project) == ["-m pip install --disable-pip-version-check -c constraints.txt -e .[dev]"]
    assert not (project / ".venv" / "made.log").exists(), "a 3.11 venv is kept"
    _make(project, "install")
    assert len(_installs(project)) == 1, "a second run must install nothing"
    stamp = project / ".venv" / ".installed"
    later = stamp.stat().st_mtime + 10
    os.utime(project / "constraints.txt", (later, later))
    _make(project, "install")
    assert len(_installs(project)) == 2, "changed constraints must reinstall"


def test_a_venv_made_with_another_python_is_rebuilt_and_installed_into(project: Path) -> None:
    _fake(project / ".venv" / "bin" / "python", "3.12")
    (project / ".venv" / "installs.log").write_text("from before\n")
    done = _make(project, "install")
    assert ".venv was made with Python 3.12.0, not Python 3.11: rebuilding it" in done.stderr
    assert (project / ".venv" / "made.log").read_text() == "venv by 3.11\n"
    assert _installs(project) == ["-m pip install --disable-pip-version-check -c constraints.txt -e .[dev]"]


def test_another_interpreter_is_refused_with_what_to_do(project: Path) -> None:
    shutil.rmtree(project / ".venv")
    _fake(project / "py312", "3.12")
    done = _make(project, "install", python="py312", check=False)
    assert done.returncode != 0
    assert "edgetrace needs Python 3.11" in done.stderr and "is Python 3.12.0" in done.stderr
    assert "make PYTHON=python3.11 install" in done.stderr
    assert not (project / ".venv").exists(), "nothing was made"


def test_targets_run_the_documented_commands(project: Path) -> None:
    dry = subprocess.run(
        ["make", "-n", "demo", "paper", "up", "down", "status", "test", "lint", "bench"],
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
    assert ".venv/bin/edgetrace down" in dry and ".venv/bin/edgetrace status" in dry
    assert ".venv/bin/pytest tests" in dry
    assert ".venv/bin/ruff check" in dry and ".venv/bin/mypy" in dry
    assert ".venv/bin/edgetrace bench --out results/bench" in dry
