"""Where this code runs from, in a checkout and in an installed wheel alike.

``PACKAGE_DIR`` is the ``edgetrace`` package: the checkout's edgetrace/ folder (symlinks to the top-level
folders) or site-packages/edgetrace. compose.yaml and deploy/zenoh/router.json5 ship inside it, so the
launcher reads them from there either way. ``IMPORT_ROOT`` is the folder it is imported from (the
checkout, or site-packages): services start there, so ``python -m edgetrace...`` resolves as it does here.
"""

from __future__ import annotations

from pathlib import Path

import edgetrace

PACKAGE_DIR = Path(edgetrace.__file__).parent
IMPORT_ROOT = PACKAGE_DIR.parent
COMPOSE_FILE = PACKAGE_DIR / "compose.yaml"
ROUTER_ACL = PACKAGE_DIR / "deploy" / "zenoh" / "router.json5"


def checkout() -> Path | None:
    """The source checkout this code runs from (PYTHONPATH or an editable install), None for a wheel."""
    root = PACKAGE_DIR.resolve().parent
    return root if (root / "pyproject.toml").is_file() and (root / "shared").is_dir() else None
