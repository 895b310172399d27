"""Where the local launcher keeps what it writes: ``$EDGETRACE_HOME`` if set (tests give each its own),
else ``.edgetrace/`` in the checkout (stack logs in ``runs/`` beside it), or ``~/.edgetrace`` (logs in its
``runs/``) for an installed wheel, which has no checkout to write into.

    .edgetrace/stacks/<name>.json   one state file per running stack (``edgetrace up --name``, else its port)
    .edgetrace/volumes/             the named volumes of the default stack; volumes-<name>/ for a named one
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from edgetrace.shared.errors import ConfigError
from edgetrace.shared.locations import checkout

HOME_ENV = "EDGETRACE_HOME"
DEFAULT_PORT = 7447
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def home() -> Path:
    """The launcher's folder: ``$EDGETRACE_HOME``, ``<checkout>/.edgetrace`` or ``~/.edgetrace``."""
    value = os.environ.get(HOME_ENV)
    if value:
        return Path(value)
    root = checkout()
    return root / ".edgetrace" if root else Path.home() / ".edgetrace"


def stacks_dir() -> Path:
    """The folder of the state files, one per running stack."""
    return home() / "stacks"


def state_file(name: str) -> Path:
    return stacks_dir() / f"{check_name(name)}.json"


def volumes_dir(name: str | None = None) -> Path:
    """Local folders of compose's named volumes: shared by unnamed stacks, one per ``--name``."""
    return home() / ("volumes" if name is None else f"volumes-{check_name(name)}")


def runs_dir() -> Path:
    """Where each stack's log folder goes: ``runs/`` in the checkout, else under the launcher's folder."""
    root = checkout()
    return root / "runs" if root and not os.environ.get(HOME_ENV) else home() / "runs"


def check_name(name: str) -> str:
    """A stack name usable as a file name; ConfigError saying what is allowed otherwise."""
    if not _NAME.match(name):
        raise ConfigError(f"--name must be 1-64 letters, digits, '_', '.' or '-' (not first); got {name!r}",
                          field="name")
    return name
