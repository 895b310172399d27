"""The model store: one file per model, ``{name}.gplvm``, in a folder; the previous file kept as ``.bak``.

A store file is a msgpack map ``{"format": "edgetrace-gplvm-file", "version": 1, "sha256": <32 bytes>,
"document": <the ModelDocument's bytes>}``: the SHA-256 covers every byte of the document, and a change to
the map around it breaks its decoding, so a bit flip anywhere in the file is found. Files written before
the checksum (a bare ModelDocument) still load, with a warning, after the document's own checks: they hold
models learnt on a rig, and refusing them would take every existing model down at the upgrade; the next
change of such a model writes it with its checksum.

Writes are atomic and durable before the reply: a temporary file in the same folder, fsync, rename over
the old file, fsync of the folder. Reading a file checks it with lstat before opening it (a FIFO, a
directory, a symlink or a file over MAX_FILE_BYTES is reported, never opened) and opens it with
O_NOFOLLOW | O_NONBLOCK, so nothing in the folder can hang start-up. A file that cannot be read is reported
as ``Unreadable`` and left exactly where it is (never replaced or deleted).

Backups: an import that replaces a model, and a reset, first keep the model's current file as
``{name}.gplvm.bak`` beside it (one per model: the file as it was before the last replace or reset). To
restore it, import it back (``edgetrace model import NAME models/NAME.gplvm.bak --replace``: import takes
a store file and checks its checksum), or stop the server, ``mv NAME.gplvm.bak NAME.gplvm``, and start it.
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgspec

from edgetrace.shared.errors import ConfigError, EdgetraceError, MessageError
from edgetrace.shared.keys import check_name
from edgetrace.shared.model_messages import DOCUMENT_FORMAT

log = logging.getLogger(__name__)
SUFFIX = ".gplvm"
BACKUP_SUFFIX = ".bak"
FILE_FORMAT = "edgetrace-gplvm-file"
FILE_VERSION = 1
# 32 MiB holds a model of about 16,000 taps (254 float64 taxels each), far more than a traced contour
MAX_FILE_BYTES = 32 * 2**20
_OPEN_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC


class StoreFile(msgspec.Struct, forbid_unknown_fields=True):
    """What a store file holds: a ModelDocument's bytes and their SHA-256."""

    format: str
    version: int
    sha256: bytes
    document: bytes


class _Head(msgspec.Struct):
    """Only the ``format`` field of a map: tells a bare (pre-checksum) ModelDocument apart."""

    format: str


class StoreError(EdgetraceError):
    """The store folder could not be written, or one of its files cannot be read."""

    code = "store"


@dataclass(frozen=True)
class Unreadable:
    """A store file that failed to load, and why; it is reported and left in place."""

    name: str
    path: Path
    reason: str


def wrap(document: bytes) -> bytes:
    """The store file of ``document``: the document with its SHA-256."""
    digest = hashlib.sha256(document).digest()
    return msgspec.msgpack.encode(StoreFile(FILE_FORMAT, FILE_VERSION, digest, document))


def unwrap(data: bytes) -> tuple[bytes, bool]:
    """(document, checksummed) from a store file, or from a bare ModelDocument (checksummed False);
    MessageError if it is neither, or its checksum does not match."""
    if not data:
        raise MessageError("it is empty (0 bytes)")
    try:
        file = msgspec.msgpack.decode(data, type=StoreFile)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        if _is_bare_document(data):
            return data, False
        raise MessageError(f"neither a store file ({FILE_FORMAT}) nor a ModelDocument: {exc}") from exc
    if (file.format, file.version) != (FILE_FORMAT, FILE_VERSION):
        raise MessageError(f"store file must be {FILE_FORMAT} version {FILE_VERSION}; "
                           f"got {file.format!r} version {file.version} instead")
    digest = hashlib.sha256(file.document).hexdigest()
    if file.sha256.hex() != digest:
        raise MessageError(f"checksum mismatch: the file says sha256 {file.sha256.hex()}, its document "
                           f"has {digest} (the file was changed or damaged)")
    return file.document, True


def _is_bare_document(data: bytes) -> bool:
    try:
        return msgspec.msgpack.decode(data, type=_Head).format == DOCUMENT_FORMAT
    except (msgspec.ValidationError, msgspec.DecodeError):
        return False


def read_regular(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of ``path`` if it is a regular file (not a symlink) of at most ``limit`` bytes; never
    opens anything else, so a FIFO or device cannot block. StoreError (or OSError) says what it is."""
    _check_regular(path, os.lstat(path), limit)
    fd = os.open(path, _OPEN_FLAGS)
    with os.fdopen(fd, "rb") as f:
        _check_regular(path, os.fstat(f.fileno()), limit)
        data = f.read(limit + 1)
    if len(data) > limit:
        raise StoreError(f"{path} grew beyond {limit} bytes while it was read")
    return data


def _check_regular(path: Path, st: os.stat_result, limit: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise StoreError(f"{path} is {_kind(path, st.st_mode)}, not a regular file")
    if st.st_size > limit:
        raise StoreError(f"{path} has {st.st_size} bytes, over the store's limit of {limit}")


def _kind(path: Path, mode: int) -> str:
    if stat.S_ISLNK(mode):
        return f"a symlink (to {os.readlink(path)!r})"
    kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    return next((what for test, what in kinds if test(mode)), f"of file type {stat.S_IFMT(mode):o}")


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

    def backup_path(self, name: str) -> Path:
        return self.folder / f"{check_name(name, 'model name')}{SUFFIX}{BACKUP_SUFFIX}"

    def entries(self) -> Iterator[tuple[str, Path]]:
        """(name, path) of every entry named ``*.gplvm``, whatever it is (file, FIFO, directory, link);
        the name is the file name without the suffix, not yet checked."""
        with os.scandir(self.folder) as scan:
            found = sorted(e.name for e in scan if e.name.endswith(SUFFIX))
        for file_name in found:
            yield file_name[: -len(SUFFIX)], self.folder / file_name

    def exists(self, name: str) -> bool:
        """Whether anything (even a broken symlink) is at the model's path."""
        return os.path.lexists(self.path(name))

    def load(self, name: str) -> bytes:
        """The model's document, its checksum verified; StoreError, MessageError or OSError say why not."""
        path = self.path(name)
        document, checksummed = unwrap(read_regular(path))
        if not checksummed:
            log.warning("model file %s has no checksum (written before checksums); loading it after the "
                        "document's checks: its next change writes it with one", path)
        return document

    def save(self, name: str, document: bytes, *, backup: bool = False) -> None:
        """Write ``document`` as the model's file atomically and durably; with ``backup``, first keep the
        current file (if any) as the model's ``.bak``."""
        target = self.path(name)
        if backup and target.exists():
            self._write(self.backup_path(name), read_regular(target))
        self._write(target, wrap(document))

    def delete(self, name: str) -> bool:
        """Move the model's file to its ``.bak`` (replacing an older backup); False if there was none."""
        try:
            os.replace(self.path(name), self.backup_path(name))
        except FileNotFoundError:
            return False
        except OSError as exc:
            raise StoreError(f"could not move {self.path(name)} to its backup: {exc}") from exc
        self._sync_folder()
        return True

    def _write(self, target: Path, data: bytes) -> None:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=self.folder)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            Path(tmp).unlink(missing_ok=True)
            raise StoreError(f"could not write {target}: {exc}") from exc
        self._sync_folder()

    def _sync_folder(self) -> None:
        fd = os.open(self.folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
