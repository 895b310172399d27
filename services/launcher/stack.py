"""LocalStack: compose.yaml's services of one profile as local processes around a Python zenoh router.

    with LocalStack(profile="sim") as stack:
        with Bus(stack.bus_config) as bus:
            ...

The ``router`` service is replaced by ``python -m edgetrace.shared.router`` on a free loopback port; every
other service of the profile runs with its compose command and environment (``EDGETRACE_ZENOH_CONNECT``
pointed at that router, container paths under its volumes mapped to local folders), started in ``depends_on``
order once its dependencies' liveliness tokens are up. Each process gets its own session and process
group, so a terminal's Ctrl-C reaches only the launcher, which stops them in reverse order.

``supervise`` restarts a process that dies (``RestartPolicy``: backoff, a limit per minute) and says so.
With ``secure_dir`` (``edgetrace secure init``) the router takes deploy/zenoh/router.json5 on a TLS port
and each service logs in as its identity (``secure.SERVICE_IDENTITY``); the launcher watches as "tool".
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from edgetrace.services.launcher.compose import DEFAULT_FILE, ROUTER, Compose, Service, load
from edgetrace.services.launcher.datalock import DataLock
from edgetrace.services.launcher.paths import runs_dir, volumes_dir
from edgetrace.services.launcher.ports import busy
from edgetrace.services.launcher.restart import RestartPolicy
from edgetrace.services.launcher.secure import config_for, identity_config, router_config
from edgetrace.services.launcher.state import holder_of
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import EdgetraceError
from edgetrace.shared.keys import AliveKey
from edgetrace.shared.locations import IMPORT_ROOT
from edgetrace.shared.router import free_port

STOP_TIMEOUT_S = 5.0
TAIL_LINES = 20
_PYTHONS = ("python", "python3", "python3.11")


class StackError(EdgetraceError):
    """A service of the local stack failed to start, died, or did not come up in time."""

    code = "stack"


@dataclasses.dataclass
class Process:
    """One running process of the stack: how it was started (to restart it), where it logs, and when it
    was restarted (monotonic times)."""

    name: str
    popen: subprocess.Popen[bytes]
    log: Path
    cmd: list[str]
    env: dict[str, str]
    cwd: Path
    restarts: list[float] = dataclasses.field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @classmethod
    def start(cls, name: str, cmd: list[str], env: Mapping[str, str], cwd: Path, log: Path) -> Process:
        """Start ``cmd`` in its own session (so a terminal's Ctrl-C reaches only the launcher), appending
        its output to ``log``."""
        return cls(name, _popen(cmd, env, cwd, log), log, list(cmd), dict(env), cwd)

    def restart(self) -> None:
        """Start this process again the same way, noting the restart in its log."""
        self.note(f"restarting {self.name}")
        self.restarts.append(time.monotonic())
        self.popen = _popen(self.cmd, self.env, self.cwd, self.log)

    def note(self, line: str) -> None:
        """Append a launcher line to this process's log, so the log tells what happened to it."""
        with self.log.open("a") as out:
            out.write(f"--- edgetrace up {dt.datetime.now().isoformat(timespec='seconds')}: {line}\n")

    def tail(self, lines: int = TAIL_LINES) -> str:
        """The last ``lines`` lines of this process's log."""
        try:
            text = self.log.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def report(self) -> str:
        """How this process is (exit code, or still running) with its last log lines."""
        code = self.popen.poll()
        state = "is still running" if code is None else f"exited with code {code}"
        body = "\n".join(f"    {line}" for line in self.tail().splitlines()) or "    (empty log)"
        return f"{self.name} (pid {self.pid}) {state}; last lines of {self.log}:\n{body}"


@dataclasses.dataclass(frozen=True)
class Status:
    name: str
    pid: int
    running: bool
    key: str | None


class _Tokens:
    """The liveliness tokens on the router, kept current from the bus's liveliness events."""

    def __init__(self) -> None:
        self.present: dict[str, set[str]] = {}
        self.changed = threading.Condition()

    def on_token(self, token: AliveKey, present: bool) -> None:
        with self.changed:
            tokens = self.present.setdefault(token.service, set())  # their keys, by service
            if present:
                tokens.add(token.key)
            else:
                tokens.discard(token.key)
            self.changed.notify_all()

    def up(self, service: str) -> bool:
        return bool(self.present.get(service))

    def key(self, service: str, pid: int) -> str | None:
        """The token of ``service`` whose instance is that pid (``host-pid``), else any of its tokens."""
        tokens = sorted(self.present.get(service, ()))
        mine = [t for t in tokens if t.endswith(f"-{pid}")]
        chosen = mine or tokens
        return chosen[0] if chosen else None


class LocalStack:
    """A profile of compose.yaml as local processes; on exit all stop (reverse order, TERM then KILL).

    ``port`` fixes the router's loopback port (None: a free one); ``name`` picks the data folder
    (paths.volumes_dir) unless ``data_dir`` is given, which the stack locks while it runs. ``base_env``
    (default: this process's environment), ``cwd`` (default: the folder the code is imported from, not the
    compose file's, which may be inside the installed package) and ``exec_prefix`` (e.g. ``setpriv
    --reuid ...``) let a test run the processes as a container would: another user, another folder,
    compose's env only.
    """

    def __init__(
        self,
        profile: str | None = "sim",
        compose_file: Path | str = DEFAULT_FILE,
        log_dir: Path | str | None = None,
        env: Mapping[str, str] | None = None,
        *,
        data_dir: Path | str | None = None,
        timeout_s: float = 120.0,
        python: str = sys.executable,
        secure_dir: Path | str | None = None,
        port: int | None = None,
        name: str | None = None,
        base_env: Mapping[str, str] | None = None,
        cwd: Path | str | None = None,
        exec_prefix: Sequence[str] = (),
    ) -> None:
        self.profile = profile
        self.compose_file = Path(compose_file).resolve()
        self.log_dir = Path(log_dir) if log_dir else None
        self.name = name
        self.data_dir = Path(data_dir) if data_dir else volumes_dir(name)
        self.port = port
        if port is not None and not 0 < port < 65536:
            raise StackError(f"--port must be in 1..65535; got {port}")
        self.env = dict(env or {})
        self.base_env = dict(os.environ if base_env is None else base_env)
        self.cwd = Path(cwd) if cwd else IMPORT_ROOT
        self.exec_prefix = list(exec_prefix)
        self.timeout_s = timeout_s
        self.python = python
        self.secure_dir = Path(secure_dir) if secure_dir else None
        if self.secure_dir is not None:
            router_config(self.secure_dir)  # fail now, with the command that makes it, if it is missing
        self.endpoint = ""
        self.processes: list[Process] = []
        self._bus: Bus | None = None
        self._tokens = _Tokens()
        self._stopped = False
        self._lock: DataLock | None = None

    def __enter__(self) -> LocalStack:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def bus_config(self) -> BusConfig:
        """How a client joins this stack's router."""
        if not self.endpoint:
            raise StackError("the stack is not started")
        if self.secure_dir is not None:
            tool = identity_config(self.secure_dir, "tool")
            return BusConfig(connect=(self.endpoint,), config=tool, connect_timeout_s=10.0)
        return BusConfig(connect=(self.endpoint,), connect_timeout_s=10.0)

    def start(self) -> None:
        """Start the router, then each service once its dependencies are up; wait for every token."""
        compose = load(self.compose_file)
        services = compose.select(self.profile)
        self._check_port()
        self._lock = DataLock(self.data_dir, f"edgetrace stack {self.name or self.port or '(unnamed)'}")
        try:
            if self.log_dir is None:
                self.log_dir = _new_run_dir(runs_dir())
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._start_router()
            self._lock.note(f"edgetrace stack {self.name or self.port or '(unnamed)'} on {self.endpoint}")
            started: set[str] = set()
            for service in services:
                self._wait_up([d for d in service.depends_on if d in started or d == ROUTER])
                self._spawn(service.name, self._command(service), self._service_env(compose, service),
                            self._workdir(compose, service))
                started.add(service.name)
            self._wait_up([s.name for s in services])
        except BaseException:
            self.stop()
            raise

    def statuses(self) -> list[Status]:
        """Every process of the stack: pid, whether it runs, its liveliness key."""
        with self._tokens.changed:
            return [
                Status(p.name, p.pid, p.popen.poll() is None, self._tokens.key(p.name, p.pid))
                for p in self.processes
            ]

    def dead(self) -> list[Process]:
        """Processes of the stack that have exited."""
        return [p for p in self.processes if p.popen.poll() is not None]

    def table(self) -> str:
        """The status table ``edgetrace up`` prints."""
        rows = [("SERVICE", "PID", "STATE", "LIVELINESS KEY")]
        rows += [
            (s.name, str(s.pid), "running" if s.running else "exited", s.key or "-") for s in self.statuses()
        ]
        widths = [max(len(r[i]) for r in rows) for i in range(3)]
        lines = [
            "  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True)) + "  " + r[3] for r in rows
        ]
        head = (
            f"edgetrace stack (profile {self.profile or 'none'}), router {self.endpoint}, logs {self.log_dir}"
        )
        return "\n".join([head, *lines])

    def supervise(
        self,
        stop: threading.Event,
        policy: RestartPolicy,
        say: Callable[[str], None],
        on_restart: Callable[[Process], None] = lambda _: None,
        poll_s: float = 0.1,
    ) -> list[Process]:
        """Until ``stop`` is set, restart every process that exits (``policy``'s delay and limit), telling
        ``say`` each time; return the processes that died more often than the policy allows (the stack
        should stop then), or [] once stopped."""
        due: dict[int, float] = {}  # index in self.processes -> when to restart it
        while not stop.wait(poll_s):
            now = time.monotonic()
            for i, proc in enumerate(self.processes):
                if i in due or proc.popen.poll() is None:
                    continue
                _signal_group(proc.pid, signal.SIGKILL)  # whatever it left behind in its group
                if not policy.allows(proc.restarts, now):
                    proc.note(f"exited with code {proc.popen.returncode}; not restarted (too many restarts)")
                    return [proc]
                due[i] = now + policy.delay(proc.restarts, now)
                proc.note(f"exited with code {proc.popen.returncode}")
                say(f"service died: {proc.report()}\nrestarting {proc.name} in {due[i] - now:.2f} s "
                    f"(restart {policy.recent(proc.restarts, now) + 1} of at most {policy.max_restarts} "
                    f"within {policy.window_s:g} s)")
            for i, when in sorted(due.items()):
                if when <= now:
                    proc = self.processes[i]
                    proc.restart()
                    del due[i]
                    on_restart(proc)
                    say(f"restarted {proc.name} (pid {proc.pid})")
        return []

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop services in reverse start order, the router last, within ``timeout_s`` (idempotent)."""
        if self._stopped:
            return
        self._stopped = True
        deadline = time.monotonic() + timeout_s
        services = [p for p in reversed(self.processes) if p.name != ROUTER]
        routers = [p for p in self.processes if p.name == ROUTER]
        for i, proc in enumerate(services):
            terminate(proc.popen, _share(deadline, len(services) + len(routers) - i))
        if self._bus is not None:
            self._bus.close()
        for proc in routers:
            terminate(proc.popen, _share(deadline, 1))
        if self._lock is not None:
            self._lock.release()

    def local_path(self, service: str, value: str) -> str:
        """``value`` (a path inside ``service``'s container) as the local folder its mount maps to."""
        compose = load(self.compose_file)
        return self._local_path(compose, compose.services[service], value)

    def exec_settings(self, service: str) -> tuple[dict[str, str], Path]:
        """The environment and working folder a process started beside ``service`` gets, as
        ``docker compose exec SERVICE ...`` would give it."""
        compose = load(self.compose_file)
        spec = compose.services[service]
        return self._service_env(compose, spec), self._workdir(compose, spec) or self.cwd

    def _check_port(self) -> None:
        if self.port is not None and busy(self.port):
            raise StackError(f"port {self.port} is already in use, by {holder_of(self.port)}; "
                             "stop that or choose another '--port'")

    def _start_router(self) -> None:
        scheme = "tls" if self.secure_dir is not None else "tcp"
        self.endpoint = f"{scheme}/127.0.0.1:{self.port or free_port()}"
        cmd = [self.python, "-m", "edgetrace.shared.router", "--listen", self.endpoint]
        if self.secure_dir is not None:
            cmd += ["--config", str(router_config(self.secure_dir))]
        env = {**self.base_env, **_ONE_THREAD, "PYTHONUNBUFFERED": "1"}
        self._spawn(ROUTER, cmd, env)
        self._bus = Bus(self.bus_config, workers=1)
        self._bus.watch_alive(self._tokens.on_token)
        self._wait_up([ROUTER])

    def _spawn(self, name: str, cmd: list[str], env: Mapping[str, str], cwd: Path | None = None) -> None:
        assert self.log_dir is not None
        log = self.log_dir / f"{name}.log"
        self.processes.append(Process.start(name, [*self.exec_prefix, *cmd], env, cwd or self.cwd, log))

    def _command(self, service: Service) -> list[str]:
        cmd = list(service.command)
        if not cmd:
            raise StackError(f"service {service.name!r} has no command in {self.compose_file}")
        if cmd[0] in _PYTHONS:
            cmd[0] = self.python
        return cmd

    def _service_env(self, compose: Compose, service: Service) -> dict[str, str]:
        env = {**self.base_env, "PYTHONUNBUFFERED": "1"}
        mapped = {k: self._local_path(compose, service, v) for k, v in service.environment.items()}
        env.update(mapped)
        env["EDGETRACE_ZENOH_CONNECT"] = self.endpoint
        env.pop("EDGETRACE_ZENOH_CONFIG", None)  # a client config of the caller's is not the services'
        if self.secure_dir is not None:
            env["EDGETRACE_ZENOH_CONFIG"] = str(config_for(self.secure_dir, service.name))
        env.update(self.env)
        return env

    def _workdir(self, compose: Compose, service: Service) -> Path | None:
        """The service's ``working_dir`` as a local folder (None: the stack's ``cwd``, the code's folder)."""
        if service.working_dir is None:
            return None
        local = Path(self._local_path(compose, service, service.working_dir))
        return local if local.is_dir() else None

    def _local_path(self, compose: Compose, service: Service, value: str) -> str:
        """``value`` with a container path under one of the service's mounts replaced by the local folder
        (a tmpfs target by a scratch folder of that service under the data folder)."""
        for target in service.tmpfs:
            if _under(value, target):
                local = self.data_dir / f"tmpfs-{service.name}"
                local.mkdir(parents=True, exist_ok=True)
                return str(local.resolve()) + value[len(target.rstrip("/")) :]
        for mount in service.mounts:
            if value == mount.target or value.startswith(mount.target.rstrip("/") + "/"):
                local = self.data_dir / mount.source if mount.named else (compose.path.parent / mount.source)
                local.mkdir(parents=True, exist_ok=True)
                return str(local.resolve()) + value[len(mount.target.rstrip("/")) :]
        return value

    def _wait_up(self, services: Iterable[str]) -> None:
        """Wait for the liveliness tokens of ``services``; raise StackError (with the log tail) if one of
        the processes exits first or the timeout passes."""
        wanted = list(services)
        deadline = time.monotonic() + self.timeout_s
        with self._tokens.changed:
            while not all(self._tokens.up(s) for s in wanted):
                if dead := self.dead():
                    raise StackError(
                        "a service died while the stack started:\n" + "\n".join(p.report() for p in dead)
                    )
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    late = [s for s in wanted if not self._tokens.up(s)]
                    tails = "\n".join(p.report() for p in self.processes if p.name in late)
                    raise StackError(f"not alive after {self.timeout_s:g} s: {late}\n{tails}")
                # a token wakes us at once; the short timeout only notices processes that exit
                self._tokens.changed.wait(min(remaining, 0.2))


def _under(path: str, target: str) -> bool:
    return path == target or path.startswith(target.rstrip("/") + "/")


_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _popen(cmd: list[str], env: Mapping[str, str], cwd: Path, log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as out:
        return subprocess.Popen(
            cmd,
            cwd=cwd,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def terminate(popen: subprocess.Popen[bytes], timeout_s: float) -> None:
    """SIGTERM the process group of ``popen``, SIGKILL it after ``timeout_s``; reap the leader."""
    if popen.poll() is None:
        _signal_group(popen.pid, signal.SIGTERM)
        try:
            popen.wait(timeout=max(timeout_s, 0.05))
        except subprocess.TimeoutExpired:
            _signal_group(popen.pid, signal.SIGKILL)
            popen.wait()
    _signal_group(popen.pid, signal.SIGKILL)  # anything the service itself left behind


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def _share(deadline: float, remaining_processes: int) -> float:
    """An equal share of the time left to ``deadline`` for each process still to stop."""
    return max(deadline - time.monotonic(), 0.0) / max(remaining_processes, 1)


def _new_run_dir(base: Path) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    for n in range(1000):
        path = base / (f"stack-{stamp}" if n == 0 else f"stack-{stamp}-{n}")
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
    raise StackError(f"cannot create a run folder under {base}")
