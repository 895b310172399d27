"""The local launcher run for real: compose files written by the tests, with small services they control."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from stack_services import EchoReply, EchoRequest, key

from edgetrace.services.launcher.restart import RestartPolicy
from edgetrace.services.launcher.stack import LocalStack, Process, StackError
from edgetrace.services.launcher.state import Recorded, StackState
from edgetrace.shared.bus import Bus
from edgetrace.shared.keys import parse_alive
from edgetrace.shared.messages import Array
from edgetrace.shared.router import free_port

pytestmark = pytest.mark.integration
HELPER = str(Path(__file__).resolve().parent / "stack_services.py")
ROOT = Path(__file__).resolve().parents[2]


def _service(mode: str, name: str, **extra: object) -> dict[str, object]:
    env = {"EDGETRACE_ZENOH_CONNECT": "tcp/router:7447", "EDGETRACE_LOG_LEVEL": "INFO"}
    return {"command": ["python", HELPER, mode, name], "environment": env, "depends_on": ["router"], **extra}


def _compose(tmp_path: Path, services: dict[str, dict[str, object]], **top: object) -> Path:
    doc = {
        "services": {
            "router": {"image": "eclipse/zenoh:1.10.2", "healthcheck": {"test": ["CMD", "true"]}},
            **services,
        },
        **top,
    }
    path = tmp_path / "compose.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state == "Z"


@pytest.fixture
def two_services(tmp_path: Path) -> Path:
    alpha = _service("echo", "alpha", volumes=["store:/data/store"])
    alpha["environment"]["STORE_DIR"] = "/data/store/models"  # type: ignore[index]
    beta = _service("echo", "beta", depends_on=["router", "alpha"], profiles=["extra"])
    return _compose(tmp_path, {"alpha": alpha, "beta": beta}, volumes={"store": None})


def test_stack_starts_in_order_serves_and_stops_everything(tmp_path: Path, two_services: Path) -> None:
    stack = LocalStack("extra", two_services, tmp_path / "logs", data_dir=tmp_path / "data", timeout_s=60)
    with stack:
        assert [p.name for p in stack.processes] == ["router", "alpha", "beta"]
        statuses = stack.statuses()
        assert all(s.running for s in statuses)
        assert all(parse_alive(s.key).service == s.name for s in statuses if s.key)
        assert all(s.key is not None and s.key.endswith(f"-{s.pid}") for s in statuses)
        table = stack.table()
        assert all(str(s.pid) in table and s.key in table for s in statuses if s.key)
        with Bus(stack.bus_config) as bus:
            reply = bus.request(key("beta", "echo"), EchoRequest(values=Array.of(np.ones(3))), EchoReply)
            assert reply.pid == stack.processes[2].pid
        pids = [p.pid for p in stack.processes]
    assert all(_gone(pid) for pid in pids)
    assert (tmp_path / "data" / "store").is_dir()
    for name in ("router", "alpha", "beta"):
        assert (tmp_path / "logs" / f"{name}.log").stat().st_size > 0
    # reverse order: beta logged its stop before alpha, and both before the router went
    stopped = {n: (tmp_path / "logs" / f"{n}.log").stat().st_mtime_ns for n in ("alpha", "beta")}
    assert stopped["beta"] <= stopped["alpha"]


def test_profile_selects_services_and_env_paths_map_to_local_folders(
    tmp_path: Path, two_services: Path
) -> None:
    with LocalStack(None, two_services, tmp_path / "logs", data_dir=tmp_path / "data") as stack:
        assert [p.name for p in stack.processes] == ["router", "alpha"]
        environ = Path(f"/proc/{stack.processes[1].pid}/environ").read_bytes().split(b"\0")
        env = dict(e.decode().split("=", 1) for e in environ if b"=" in e)
    assert env["STORE_DIR"] == str((tmp_path / "data" / "store").resolve()) + "/models"
    assert env["EDGETRACE_ZENOH_CONNECT"] == stack.endpoint
    assert stack.endpoint.startswith("tcp/127.0.0.1:")


def test_unknown_profile_is_refused(tmp_path: Path, two_services: Path) -> None:
    with pytest.raises(Exception, match="profile must be one of"):
        LocalStack("nope", two_services, tmp_path / "logs").start()


def test_a_service_that_dies_at_start_is_reported_with_its_log_and_nothing_is_left(tmp_path: Path) -> None:
    path = _compose(tmp_path, {"alpha": _service("echo", "alpha"), "broken": _service("crash", "broken")})
    stack = LocalStack(None, path, tmp_path / "logs", timeout_s=60)
    with pytest.raises(StackError) as info:
        stack.start()
    assert "broken" in str(info.value) and "exited with code 3" in str(info.value)
    assert "the flux capacitor is missing" in str(info.value)
    assert all(_gone(p.pid) for p in stack.processes)


def _until(condition: Callable[[], bool], timeout_s: float = 60.0) -> None:
    """Wait for ``condition`` (checked every 50 ms), failing after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        threading.Event().wait(0.05)


def _ready(proc: Process) -> bool:
    """The service logged its "ready" line (written just after its token is declared)."""
    return f"{proc.name} ready" in proc.tail(200)


@contextlib.contextmanager
def _supervised(stack: LocalStack, policy: RestartPolicy) -> Iterator[tuple[list[str], list[list[Process]]]]:
    """Run ``stack.supervise`` in a thread; yield what it said and what it returned (once it returns)."""
    said: list[str] = []
    result: list[list[Process]] = []
    stop = threading.Event()
    thread = threading.Thread(target=lambda: result.append(stack.supervise(stop, policy, said.append)))
    thread.start()
    try:
        yield said, result
    finally:
        stop.set()
        thread.join(timeout=30)


def test_a_service_that_dies_later_is_reported_and_restarted(tmp_path: Path) -> None:
    path = _compose(tmp_path, {"alpha": _service("echo", "alpha")})
    with LocalStack(None, path, tmp_path / "logs") as stack:
        alpha = stack.processes[1]
        _until(lambda: _ready(alpha))
        first = alpha.pid
        with _supervised(stack, RestartPolicy(first_delay_s=0.05)) as (said, _):
            os.kill(first, signal.SIGKILL)
            _until(lambda: any(s.startswith("restarted alpha") for s in said))
            assert alpha.pid != first
            _until(lambda: (stack.statuses()[1].key or "").endswith(f"-{alpha.pid}"))
            with Bus(stack.bus_config) as bus:
                reply = bus.request(key("alpha", "echo"), EchoRequest(values=Array.of(np.ones(2))), EchoReply)
            assert reply.pid == alpha.pid
        died = next(s for s in said if s.startswith("service died"))
        assert "exited with code -9" in died and "alpha ready" in died and "restarting alpha in" in died
        log = alpha.log.read_text()
        assert "exited with code -9" in log and "restarting alpha" in log
        assert log.count("alpha ready") == 2, "the restarted process logs to the same file"


def test_a_dead_router_is_restarted_on_its_endpoint_and_the_services_rejoin(tmp_path: Path) -> None:
    path = _compose(tmp_path, {"alpha": _service("echo", "alpha")})
    with LocalStack(None, path, tmp_path / "logs") as stack:
        router, alpha = stack.processes[0], stack.processes[1]
        first = router.pid
        with _supervised(stack, RestartPolicy(first_delay_s=0.05)) as (said, _):
            os.kill(first, signal.SIGKILL)
            _until(lambda: any(s.startswith("restarted router") for s in said))
            _until(lambda: (stack.statuses()[0].key or "").endswith(f"-{router.pid}"))
            with Bus(stack.bus_config) as bus:
                bus.wait_alive(["alpha"], timeout_s=60.0)
                reply = bus.request(key("alpha", "echo"), EchoRequest(values=Array.of(np.ones(2))), EchoReply)
        assert router.pid != first and reply.pid == alpha.pid, "alpha was not restarted: it rejoined"


def test_a_service_that_keeps_dying_is_given_up_after_the_limit(tmp_path: Path) -> None:
    path = _compose(tmp_path, {"alpha": _service("echo", "alpha")})
    with LocalStack(None, path, tmp_path / "logs") as stack:
        alpha = stack.processes[1]
        policy = RestartPolicy(max_restarts=2, first_delay_s=0.01, max_delay_s=0.05)
        with _supervised(stack, policy) as (said, result):
            for n in range(1, 3):
                _until(lambda n=n: alpha.log.read_text().count("alpha ready") == n)
                os.kill(alpha.pid, signal.SIGKILL)
                _until(lambda n=n: sum(s.startswith("restarted alpha") for s in said) == n)
            _until(lambda: alpha.log.read_text().count("alpha ready") == 3)
            os.kill(alpha.pid, signal.SIGKILL)
            _until(lambda: bool(result))
        assert [p.name for p in result[0]] == ["alpha"]
        assert "not restarted (too many restarts)" in alpha.log.read_text()


def test_restart_policy_backs_off_and_limits_restarts_per_window() -> None:
    policy = RestartPolicy(max_restarts=3, window_s=60.0, first_delay_s=0.5, max_delay_s=1.5)
    assert [policy.delay([0.0] * n, 1.0) for n in range(4)] == [0.5, 1.0, 1.5, 1.5]
    assert policy.allows([0.0, 1.0], 2.0) and not policy.allows([0.0, 1.0, 2.0], 3.0)
    assert policy.allows([0.0, 1.0, 2.0], 61.5), "restarts older than the window do not count"
    assert not RestartPolicy(max_restarts=0).allows([], 0.0)
    with pytest.raises(Exception, match="max_restarts must be 0 or more"):
        RestartPolicy(max_restarts=-1)


def test_a_service_ignoring_sigterm_is_killed_within_the_stop_budget(tmp_path: Path) -> None:
    path = _compose(tmp_path, {"stubborn": _service("stubborn", "stubborn")})
    stack = LocalStack(None, path, tmp_path / "logs")
    with stack:
        pids = [p.pid for p in stack.processes]
    assert stack.processes[1].popen.returncode == -signal.SIGKILL
    assert all(_gone(pid) for pid in pids)


def _up_command(tmp_path: Path, compose: Path, state: Path) -> list[str]:
    """``edgetrace up`` on ``compose`` with its state, logs and data under ``tmp_path``."""
    return [sys.executable, "-m", "edgetrace.services.cli", "up", "--file", str(compose),
            "--state", str(state), "--logs", str(tmp_path / "logs"), "--data", str(tmp_path / "data"),
            "--port", str(free_port())]


def _up(tmp_path: Path, compose: Path) -> tuple[subprocess.Popen[str], StackState]:
    state = tmp_path / "state.json"
    cmd = _up_command(tmp_path, compose, state)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("ready"):
            break
    else:
        pytest.fail(f"edgetrace up never became ready: {''.join(lines)}")
    out = "".join(lines)
    loaded = StackState.load(state)
    assert all(str(p.pid) in out for p in loaded.processes)
    return proc, loaded


def _down(state: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "edgetrace.services.cli", "down", "--state", str(state)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=30)


def _all_gone(state: StackState) -> bool:
    return all(_gone(p.pid) for p in [state.launcher, *state.processes])


def test_edgetrace_up_then_down_stops_everything(tmp_path: Path) -> None:
    compose = _compose(tmp_path, {"alpha": _service("echo", "alpha"), "beta": _service("echo", "beta")})
    proc, state = _up(tmp_path, compose)
    assert [p.name for p in state.processes] == ["router", "alpha", "beta"]
    assert all(p.running() for p in state.processes)
    down = _down(tmp_path / "state.json")
    assert down.returncode == 0, down.stderr
    assert proc.wait(timeout=10) == 0
    assert _all_gone(state)
    assert not (tmp_path / "state.json").exists()


def test_ctrl_c_stops_the_stack(tmp_path: Path) -> None:
    proc, state = _up(tmp_path, _compose(tmp_path, {"alpha": _service("echo", "alpha")}))
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    assert _all_gone(state)


def test_down_cleans_up_after_a_killed_launcher(tmp_path: Path) -> None:
    proc, state = _up(tmp_path, _compose(tmp_path, {"alpha": _service("echo", "alpha")}))
    proc.kill()
    proc.wait(timeout=10)
    assert all(p.running() for p in state.processes), "its services outlive a SIGKILLed launcher"
    down = _down(tmp_path / "state.json")
    assert down.returncode == 0, down.stderr
    assert all(_gone(p.pid) for p in state.processes)


def test_down_without_a_stack_is_a_no_op(tmp_path: Path) -> None:
    down = _down(tmp_path / "none.json")
    assert down.returncode == 0 and "no stack is running" in down.stdout


def test_state_never_signals_a_reused_pid(tmp_path: Path) -> None:
    me = Recorded("me", os.getpid(), 0)
    assert not me.running(), "a different start time means a different process"
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"launcher": {"name": "x"}}))
    with pytest.raises(Exception, match="not a stack state file"):
        StackState.load(path)


def _up_with_stderr(tmp_path: Path, compose: Path, *extra: str) -> tuple[subprocess.Popen[str], StackState]:
    state = tmp_path / "state.json"
    proc = subprocess.Popen([*_up_command(tmp_path, compose, state), *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert any(line.startswith("ready") for line in proc.stdout)  # reads up to "ready" (or EOF)
    return proc, StackState.load(state)


def _ready_in_log(tmp_path: Path, name: str, count: int = 1) -> bool:
    log = tmp_path / "logs" / f"{name}.log"
    return log.exists() and log.read_text().count(f"{name} ready") >= count


def test_edgetrace_up_restarts_a_service_that_dies_and_down_stops_the_new_one(tmp_path: Path) -> None:
    compose = _compose(tmp_path, {"alpha": _service("echo", "alpha"), "beta": _service("echo", "beta")})
    proc, recorded = _up_with_stderr(tmp_path, compose)
    assert proc.stderr is not None
    alpha = next(p for p in recorded.processes if p.name == "alpha")
    _until(lambda: _ready_in_log(tmp_path, "alpha"))
    os.kill(alpha.pid, signal.SIGKILL)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith("restarted alpha"):
            break
    err = "".join(lines)
    assert "service died: alpha" in err and "exited with code -9" in err and "restarting alpha in" in err
    _until(lambda: StackState.load(tmp_path / "state.json").processes[1].pid != alpha.pid)
    now = StackState.load(tmp_path / "state.json")
    assert [p.name for p in now.processes] == ["router", "alpha", "beta"] and now.processes[1].running()
    assert proc.poll() is None, "the stack keeps running"
    _until(lambda: _ready_in_log(tmp_path, "alpha", 2))
    down = _down(tmp_path / "state.json")
    assert down.returncode == 0, down.stderr
    assert proc.wait(timeout=20) == 0
    assert _all_gone(recorded) and _all_gone(now)
    told = (tmp_path / "logs" / "launcher.log").read_text()
    assert "service died: alpha" in told and "restarted alpha" in told


def test_edgetrace_up_without_restarts_reports_a_death_and_stops_the_rest(tmp_path: Path) -> None:
    compose = _compose(tmp_path, {"alpha": _service("echo", "alpha"), "beta": _service("echo", "beta")})
    proc, recorded = _up_with_stderr(tmp_path, compose, "--max-restarts", "0")
    alpha = next(p for p in recorded.processes if p.name == "alpha")
    _until(lambda: _ready_in_log(tmp_path, "alpha"))
    os.kill(alpha.pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 1
    assert "service died: alpha" in err and "exited with code -9" in err and "alpha ready" in err
    assert "stopping the stack" in err
    assert _all_gone(recorded)
