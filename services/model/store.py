"""The model store: one file per model, ``{name}.gplvm`` (a ModelDocument), in a folder.

Writes are atomic and durable before the reply: a temporary file in the same folder, fsync, rename over
the old file, fsync of the folder. Loading reads every file; one that cannot be read or decoded is
reported and left exactly where it is (never replaced or deleted), and the rest are served.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from shared.errors import ConfigError, EdgetraceError
from shared.keys import check_name

log = logging.getLogger(__name__)
SUFFIX = ".gplvm"


@dataclass(frozen=True)
class Unreadable:
    """A store file that failed to load, and why."""

    path: Path
    error: str


class ModelStore:
    """Model documents on disk, keyed by model name (validated: safe as a file name)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"model store folder {self.folder} cannot be created: {exc}") from exc

    def path(self, name: str) -> Path:
        return self.folder / f"{check_name(name, 'model name')}{SUFFIX}"

    def names(self) -> list[str]:
        return sorted(p.name[: -len(SUFFIX)] for p in self.folder.glob(f"*{SUFFIX}"))

    def read(self, name: str) -> bytes:
        return self.path(name).read_bytes()

    def save(self, name: str, document: bytes) -> None:
        """Write ``document`` as the model's file atomically and durably."""
        target = self.path(name)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=self.folder)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(document)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            Path(tmp).unlink(missing_ok=True)
            raise StoreError(f"could not write {target}: {exc}") from exc
        self._sync_folder()

    def delete(self, name: str) -> bool:
        """Remove the model's file; False if there was none."""
        try:
            self.path(name).unlink()
        except FileNotFoundError:
            return False
        self._sync_folder()
        return True

    def _sync_folder(self) -> None:
        fd = os.open(self.folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class StoreError(EdgetraceError):
    """The store folder could not be written."""

    code = "store"
