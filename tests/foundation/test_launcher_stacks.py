"""Stacks side by side: one state file per stack, ``edgetrace down`` stops the one named (or the only
one), ``edgetrace status`` lists them, and a busy port or a data folder in use is refused naming who."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from edgetrace.services.launcher.state import StackState
from edgetrace.shared.router import free_port

pytestmark = pytest.mark.integration
HELPER = str(Path(__file__).resolve().parent / "stack_services.py")
ROOT = Path(__file__).resolve().parents[2]


def _compose(tmp_path: Path) -> Path:
    echo = {"command": ["python", HELPER, "echo", "alpha"], "depends_on": ["router"],
            "environment": {"EDGETRACE_ZENOH_CONNECT": "tcp/router:7447"}}
    doc = {"services": {"router": {"image": "eclipse/zenoh:1.10.2", "healthcheck": {"test": ["CMD", "true"]}},
                        "alpha": echo}}
    path = tmp_path / "compose.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "edgetrace.services.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


class Up:
    """An ``edgetrace up`` in the background, read until it is ready (or has failed)."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        cmd = [sys.executable, "-m", "edgetrace.services.cli", "up", "--file", str(_compose(tmp_path)),
               "--logs", str(tmp_path / f"logs-{len(list(tmp_path.glob('logs-*')))}"), *args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.out = ""
        for line in self.proc.stdout:
            self.out += line
            if line.startswith("ready"):
                break

    def ready(self) -> bool:
        return "ready" in self.out

    def failure(self) -> tuple[int, str]:
        """Exit code and stderr of an ``up`` that did not start."""
        _, err = self.proc.communicate(timeout=60)
        return self.proc.returncode, err

    def stop(self) -> str:
        """Stop it (if it still runs); its stderr."""
        if self.proc.poll() is None:
            self.proc.terminate()
        return self.proc.communicate(timeout=30)[1] or ""


def _state(home: Path, name: str) -> StackState:
    return StackState.load(home / "stacks" / f"{name}.json")


def test_two_stacks_run_side_by_side_and_down_stops_the_one_named(
        tmp_path: Path, edgetrace_home: Path) -> None:
    pa, pb = free_port(), free_port()
    a = Up(tmp_path, "--name", "lab-a", "--port", str(pa))
    b = Up(tmp_path, "--name", "lab-b", "--port", str(pb))
    try:
        assert a.ready() and b.ready(), (a.out, b.out)
        assert f"EDGETRACE_ZENOH_CONNECT=tcp/127.0.0.1:{pa}" in a.out
        sa, sb = _state(edgetrace_home, "lab-a"), _state(edgetrace_home, "lab-b")
        assert (sa.port, sb.port) == (pa, pb)
        assert sa.data_dir != sb.data_dir and sa.data_dir.endswith("volumes-lab-a")
        status = _cli("status")
        assert status.returncode == 0
        assert "lab-a" in status.stdout and f"tcp/127.0.0.1:{pb}" in status.stdout
        assert status.stdout.count("up 2/2") == 2

        several = _cli("down")
        assert several.returncode == 2 and "2 stacks are running" in several.stderr
        assert "lab-a" in several.stderr and "lab-b" in several.stderr
        assert sa.running() and sb.running(), "with several running and none named, none is stopped"

        one = _cli("down", "--name", "lab-a")
        assert one.returncode == 0 and "stopped stack 'lab-a'" in one.stdout, one.stderr
        assert not sa.running() and sb.running()
        assert a.proc.wait(timeout=30) == 0

        listed = _cli("status").stdout
        assert "lab-a" not in listed and "lab-b" in listed
        only = _cli("down")
        assert only.returncode == 0 and "stopped stack 'lab-b'" in only.stdout, only.stderr
        assert not sb.running()
        assert "no stack is running" in _cli("status").stdout
        assert "no stack is running" in _cli("down").stdout
    finally:
        a.stop()
        b.stop()


def test_down_by_port_stops_the_stack_on_that_port(tmp_path: Path, edgetrace_home: Path) -> None:
    port = free_port()
    up = Up(tmp_path, "--port", str(port))
    try:
        assert up.ready(), up.out
        state = _state(edgetrace_home, str(port))  # unnamed: the state file is named by the port
        down = _cli("down", "--port", str(port))
        assert down.returncode == 0, down.stderr
        assert not state.running()
    finally:
        err = up.stop()
    assert "no --profile, so no rig is started" in err, "without a profile it says that no rig runs"


def test_a_busy_port_is_refused_naming_its_holder(tmp_path: Path) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        up = Up(tmp_path, "--port", str(port))
        code, err = up.failure()
    assert code != 0 and not up.ready()
    assert f"port {port} is already in use" in err
    assert f"pid {os.getpid()}" in err, "the holder is this test's process"


def test_a_port_or_data_folder_of_a_running_stack_is_refused_naming_the_stack(
        tmp_path: Path, edgetrace_home: Path) -> None:
    port = free_port()
    first = Up(tmp_path, "--name", "first", "--port", str(port))
    try:
        assert first.ready(), first.out
        same_port = Up(tmp_path, "--name", "second", "--port", str(port))
        code, err = same_port.failure()
        assert code != 0 and "the stack 'first'" in err and "edgetrace down --name first" in err
        data = _state(edgetrace_home, "first").data_dir
        same_data = Up(tmp_path, "--port", str(free_port()), "--data", data)
        code, err = same_data.failure()
        assert code == 2 and "is in use by edgetrace stack first" in err and "--name NAME" in err
        namesake = Up(tmp_path, "--name", "first", "--port", str(free_port()))
        code, err = namesake.failure()
        assert code == 2 and "a stack named 'first' is already running" in err
        assert _state(edgetrace_home, "first").running(), "the refusals changed nothing"
    finally:
        first.stop()


def test_a_bad_name_is_refused_before_anything_starts(tmp_path: Path) -> None:
    up = Up(tmp_path, "--name", "../escape")
    code, err = up.failure()
    assert code == 2 and "--name must be" in err


def test_a_data_folder_that_cannot_be_made_is_refused_before_anything_starts(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    up = Up(tmp_path, "--port", str(free_port()), "--data", str(blocker / "data"))
    code, err = up.failure()
    assert code == 2 and f"cannot use the data folder {blocker / 'data'}" in err
