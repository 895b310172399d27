"""One stack per data folder: a model store served by two model servers goes stale in one of them, so a
stack holds an exclusive lock on its data folder while it runs (released by the kernel if it dies)."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import IO

from edgetrace.shared.errors import ConfigError

LOCK_NAME = ".stack.lock"


class DataLock:
    """The held lock of ``folder``; ``who`` is written into it so the next one can say who holds it."""

    def __init__(self, folder: Path, who: str) -> None:
        self.path = folder / LOCK_NAME
        try:
            folder.mkdir(parents=True, exist_ok=True)
            self._file: IO[str] | None = self.path.open("a+")
        except OSError as exc:
            raise ConfigError(f"cannot use the data folder {folder}: {exc.strerror or exc}",
                              field="data") from exc
        try:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.seek(0)
            holder = self._file.read().strip() or "another process"
            self._file.close()
            self._file = None
            raise ConfigError(
                f"the data folder {folder} is in use by {holder}: two stacks on one model store serve "
                "stale models; stop that stack ('edgetrace down'), or give this one its own "
                "'--name NAME' (data in volumes-NAME/) or '--data DIR'", field="data") from None
        self.note(who)

    def note(self, who: str) -> None:
        """Rewrite who holds the lock (e.g. once the router's endpoint is known)."""
        if self._file is None:
            return
        self._file.seek(0)
        self._file.truncate()
        self._file.write(f"{who} (pid {os.getpid()})\n")
        self._file.flush()

    def release(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
            self._file.close()
            self._file = None
