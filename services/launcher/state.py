"""The state files of running ``edgetrace up`` stacks, one per stack (paths.stacks_dir): who to stop, so
``edgetrace down`` and ``edgetrace status`` work from any shell, and stacks side by side stay apart.

Each pid is recorded with its start time (from /proc) so a pid reused by another program is never signalled.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from edgetrace.services.launcher.paths import stacks_dir
from edgetrace.services.launcher.ports import describe_holder
from edgetrace.shared.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Recorded:
    name: str
    pid: int
    started: int  # clock ticks since boot, field 22 of /proc/<pid>/stat

    def running(self) -> bool:
        """True while this very process (same pid and start time) exists and is not a zombie."""
        stat = _stat(self.pid)
        return stat is not None and stat[1] != "Z" and stat[2] == self.started


@dataclasses.dataclass(frozen=True)
class StackState:
    launcher: Recorded
    endpoint: str
    log_dir: str
    processes: list[Recorded]
    name: str = ""
    data_dir: str = ""
    profile: str | None = None

    @property
    def port(self) -> int | None:
        """The router's port, from its endpoint (``tcp/127.0.0.1:7447``)."""
        tail = self.endpoint.rsplit(":", 1)[-1]
        return int(tail) if tail.isdigit() else None

    def running(self) -> list[Recorded]:
        """The launcher and the processes of the stack still running."""
        return [p for p in [self.launcher, *self.processes] if p.running()]

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(dataclasses.asdict(self), indent=2))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> StackState:
        try:
            doc = json.loads(path.read_text())
            return cls(
                launcher=Recorded(**doc["launcher"]),
                endpoint=str(doc["endpoint"]),
                log_dir=str(doc["log_dir"]),
                processes=[Recorded(**p) for p in doc["processes"]],
                name=str(doc.get("name") or path.stem),
                data_dir=str(doc.get("data_dir") or ""),
                profile=doc.get("profile"),
            )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{path} is not a stack state file: {exc}") from exc


def stacks(folder: Path | None = None) -> list[tuple[Path, StackState]]:
    """Every readable state file in ``folder`` (default paths.stacks_dir), by name; unreadable ones are
    skipped (``edgetrace status`` names them)."""
    found = []
    for path in sorted((folder or stacks_dir()).glob("*.json")):
        try:
            found.append((path, StackState.load(path)))
        except ConfigError:
            continue
    return found


def holder_of(port: int) -> str:
    """Who listens on ``port``: a running stack of ours by name, else what /proc shows."""
    for _, state in stacks():
        if state.port == port and state.running():
            return (f"the stack {state.name!r} (edgetrace up, pid {state.launcher.pid}; "
                    f"'edgetrace down --name {state.name}' stops it)")
    return describe_holder(port)


def record(name: str, pid: int) -> Recorded:
    """``pid`` as it runs now; raises ConfigError if it does not."""
    stat = _stat(pid)
    if stat is None:
        raise ConfigError(f"process {pid} ({name}) is not running")
    return Recorded(name, pid, stat[2])


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(pid, state letter, start time) from /proc/<pid>/stat, or None if there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # the command name may hold spaces and parentheses
    return pid, fields[0], int(fields[19])


def pidfd_wait(pid: int, timeout_s: float) -> bool:
    """Wait until ``pid`` (not necessarily our child) exits; True if it did within ``timeout_s``."""
    import select

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        ready, _, _ = select.select([fd], [], [], max(timeout_s, 0.0))
        return bool(ready)
    finally:
        os.close(fd)
