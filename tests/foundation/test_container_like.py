"""compose.yaml's services in a container-like setting, and a full run through them using docs/compose.md's
own commands. No Docker engine is needed: the processes get the Dockerfile's ENV plus each service's compose
environment and nothing of this shell's. They run as uid 10001, the image's user (dropped with setpriv when
the test runs as root), on a read-only copy of the code, with an unwritable HOME. The named volumes and the
tmpfs are folders owned by that user."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from edgetrace.services.launcher import compose
from edgetrace.services.launcher.stack import LocalStack

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
UID = 10001  # the Dockerfile's user
CODE = ("edgetrace", "shared", "services", "sim", "experiments", "deploy")  # as the Dockerfile COPYs them
FILES = ("compose.yaml", "compose.secure.yaml", "pyproject.toml")
DOC = ROOT / "docs" / "compose.md"
SECTIONS = ("Start a run on the simulated rig", "Read the results")
PROFILE = "sim"


def image_env(dockerfile: Path) -> dict[str, str]:
    """The ``ENV KEY=VALUE ...`` settings of the Dockerfile (continuation lines joined)."""
    text = re.sub(r"\\\n", " ", dockerfile.read_text())
    env: dict[str, str] = {}
    for line in text.splitlines():
        if line.startswith("ENV "):
            env.update(pair.split("=", 1) for pair in shlex.split(line[4:]) if "=" in pair)
    return env


def doc_commands(sections: tuple[str, ...] = SECTIONS) -> list[list[str]]:
    """The ``docker compose`` commands in the ```sh blocks of those sections of docs/compose.md."""
    commands: list[list[str]] = []
    section, in_block = "", False
    for line in DOC.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
        elif line.startswith("```"):
            in_block = line.strip() == "```sh" and not in_block
        elif in_block and section in sections and line.startswith("docker compose "):
            commands.append(shlex.split(line, comments=True))
    return commands


@dataclass
class Container:
    """The setting: who the processes run as, the read-only code, HOME, the volumes, the image's env."""

    base: Path
    app: Path
    home: Path
    data: Path
    host: Path  # the user's checkout, where 'docker compose cp' copies to
    prefix: list[str]
    env: dict[str, str]

    def snapshot(self) -> dict[str, int]:
        """Every file of the code copy with its modification time."""
        return {str(p.relative_to(self.app)): p.stat().st_mtime_ns for p in sorted(self.app.rglob("*"))}


def _read_only(folder: Path) -> None:
    for path in [folder, *folder.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)


def _writable_again(folder: Path) -> None:
    for path in [folder, *folder.rglob("*")]:
        with contextlib.suppress(OSError):
            path.chmod(path.stat().st_mode | stat.S_IWUSR | stat.S_IXUSR)


def _volumes(app: Path, data: Path, owner: int | None) -> None:
    """The named volumes and tmpfs folders the profile's services mount, owned by the image's user (as
    docker makes a new volume from the image's folder, owned by uid 10001)."""
    stack = compose.load(app / "compose.yaml", env={})
    for service in [*stack.select(PROFILE), *stack.oneshots(PROFILE)]:
        folders = [data / m.source for m in service.mounts if m.named]
        folders += [data / f"tmpfs-{service.name}" for _ in service.tmpfs]
        for folder in folders:
            folder.mkdir(parents=True, exist_ok=True)
            if owner is not None:
                os.chown(folder, owner, owner)


@pytest.fixture
def container() -> Iterator[Container]:
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("the test runs as root and setpriv (util-linux) is missing to drop to uid 10001")
        prefix, owner = [setpriv, f"--reuid={UID}", f"--regid={UID}", "--clear-groups", "--"], UID
    else:
        prefix, owner = [], None  # already not root
    # pytest's own tmp folders are 0700 root: uid 10001 could not even reach them
    base = Path(tempfile.mkdtemp(prefix="edgetrace-container-", dir="/tmp" if owner is not None else None))
    base.chmod(0o755)
    app, home, data, host = base / "app", base / "home", base / "data", base / "host"
    for name in CODE:
        shutil.copytree(ROOT / name, app / name, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in FILES:
        shutil.copy(ROOT / name, app / name)
    home.mkdir()
    host.mkdir()
    _volumes(app, data, owner)
    _read_only(app)
    home.chmod(0o555)
    venv_bin = Path(sys.executable).parent
    env = {"PATH": f"{venv_bin}:/usr/local/bin:/usr/bin:/bin", **image_env(ROOT / "Dockerfile"),
           "HOME": str(home), "PYTHONPATH": str(app)}
    try:
        yield Container(base, app, home, data, host, prefix, env)
    finally:
        _writable_again(base)
        shutil.rmtree(base, ignore_errors=True)


def _exec(c: Container, stack: LocalStack, service: str, args: list[str]) -> subprocess.CompletedProcess[str]:
    """``docker compose exec SERVICE ARGS``: the service's environment, user and working folder; paths
    inside its volumes mapped to their local folders."""
    env, cwd = stack.exec_settings(service)
    program = {"edgetrace": [sys.executable, "-m", "edgetrace.services.cli"], "python": [sys.executable]}
    cmd = [*program.get(args[0], [args[0]]),
           *(stack.local_path(service, a) if a.startswith("/data/") else a for a in args[1:])]
    return subprocess.run([*c.prefix, *cmd], env=env, cwd=cwd, capture_output=True, text=True, timeout=600)


def _cp(c: Container, stack: LocalStack, source: str, dest: str) -> None:
    """``docker compose cp SERVICE:PATH DEST``, DEST relative to the user's checkout."""
    service, path = source.split(":", 1)
    shutil.copytree(stack.local_path(service, path), c.host / dest)


def _uid(pid: int) -> int:
    line = next(x for x in Path(f"/proc/{pid}/status").read_text().splitlines() if x.startswith("Uid:"))
    return int(line.split()[1])


def test_every_service_and_the_documented_run_work_as_a_container_would_run_them(
        container: Container) -> None:
    c = container
    before = c.snapshot()
    commands = doc_commands()
    assert [cmd[2] for cmd in commands] == ["exec", "exec", "cp"], "docs/compose.md's run and read commands"
    doc = compose.read(c.app / "compose.yaml", env={})
    stack = LocalStack(PROFILE, c.app / "compose.yaml", c.base / "logs", data_dir=c.data, timeout_s=180,
                       base_env=c.env, cwd=c.app, exec_prefix=c.prefix)
    outputs = []
    with stack:
        if c.prefix:
            assert {_uid(p.pid) for p in stack.processes} == {UID}, "every service runs as uid 10001"
        services = compose.load(c.app / "compose.yaml", env={})
        for service in services.select(PROFILE):
            test = doc["services"][service.name]["healthcheck"]["test"]
            assert test[0] == "CMD"
            health = _exec(c, stack, service.name, test[1:])
            assert health.returncode == 0, f"{service.name}'s healthcheck: {health.stderr}"
        for oneshot in services.oneshots(PROFILE):
            done = _exec(c, stack, oneshot.name, list(oneshot.command))
            assert done.returncode == 0 and "rig 'sim' is up" in done.stderr, done.stderr
        for cmd in commands:
            if cmd[2] == "exec":
                done = _exec(c, stack, cmd[3], cmd[4:])
                assert done.returncode == 0, f"{shlex.join(cmd)}:\n{done.stdout}\n{done.stderr}"
                outputs.append(done.stdout + done.stderr)
            else:
                _cp(c, stack, cmd[3], cmd[4])
    demo = c.host / "results" / "demo"
    metrics = json.loads((demo / "metrics.json").read_text())
    assert metrics["completed"], metrics["reason"]
    assert (demo / "run.png").stat().st_size > 0 and (demo / "run.json").is_file()
    assert "mean_error_mm" in outputs[0] and "run.png" in outputs[0], "the run printed its metrics table"
    assert "metrics.json" in outputs[1] and "run.png" in outputs[1], "the ls of the results volume"
    assert list((c.data / "models").glob("*.gplvm")), "the model was written to the models volume"
    assert (c.data / "tmpfs-coordinator" / "matplotlib").is_dir(), "matplotlib's cache went to /tmp"
    assert c.snapshot() == before, "nothing was written into the code"
    assert list(c.home.iterdir()) == [], "nothing was written into HOME"
    told = "".join(outputs) + "".join(p.log.read_text(errors="replace") for p in stack.processes)
    assert "Permission denied" not in told and "Read-only file system" not in told
    assert "created a temporary cache directory" not in told, "matplotlib found its MPLCONFIGDIR"
