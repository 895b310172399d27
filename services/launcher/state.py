"""The state file of a running ``edgetrace up``: who to stop, so ``edgetrace down`` works from any shell.

Each pid is recorded with its start time (from /proc) so a pid reused by another program is never signalled.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from services.launcher.compose import ROOT
from shared.errors import ConfigError

DEFAULT_STATE = ROOT / ".edgetrace" / "stack.json"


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
            )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{path} is not a stack state file: {exc}") from exc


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
