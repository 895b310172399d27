"""What a run request asks for, checked before any work: output folders (writable, confined to their
results root) and the policy variables ``EDGETRACE_POLICY_*``. Kept light (no plotting, no bus) so the
CLI checks its flags in a blink."""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from edgetrace.services.coordinator.settings import ENV_PREFIX, PolicySettings
from edgetrace.shared.errors import ConfigError


def prepare_out_dir(out_dir: str | Path) -> Path:
    """Check, before any work and without creating anything, that ``out_dir`` can be written: a folder
    or not there yet, below a folder this process can write into; ConfigError saying what is wrong
    otherwise (a file in the way, no permission, a read-only disk)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a folder", field="out_dir")
    base = next(p for p in (out, *out.parents) if p.exists() or p == Path(p.anchor or "."))
    if not base.is_dir():
        raise ConfigError(f"cannot create {out}: {base} is not a folder", field="out_dir")
    try:
        with tempfile.NamedTemporaryFile(dir=base, prefix=".edgetrace-write-test-"):
            pass
    except OSError as exc:
        raise ConfigError(f"cannot write into {base} (for {out}): {exc.strerror or exc}",
                          field="out_dir") from exc
    return out


def confined(root: Path, relative: str) -> Path:
    """``root / relative`` resolved, if it is a folder strictly below ``root``; a path that leads out of
    it (``..``, an absolute path, a symlink out) is refused with ConfigError (field ``out_dir``)."""
    base = root.resolve()
    out = (base / relative).resolve()
    if base not in out.parents:
        raise ConfigError(f"{relative!r} is not a folder below the results root {base}", field="out_dir")
    return out


def policy_env(env: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The policy settings ``EDGETRACE_POLICY_*`` sets in ``env`` (default os.environ), checked: a bad
    value raises ConfigError naming the variable."""
    env = os.environ if env is None else env
    given = {k[len(ENV_PREFIX):].lower() for k in env if k.startswith(ENV_PREFIX)}
    known = set(PolicySettings.__dataclass_fields__)
    unknown = sorted(given - known)
    if unknown:
        names = ", ".join(ENV_PREFIX + u.upper() for u in unknown)
        raise ConfigError(f"unknown policy variable(s) {names}; known: "
                          f"{', '.join(ENV_PREFIX + k.upper() for k in sorted(known))}")
    try:
        settings = PolicySettings.from_env(dict(env))
    except ConfigError as exc:
        named = re.sub(r"(?<![\w-])(" + "|".join(sorted(given, key=len, reverse=True)) + r")(?![\w-])",
                       lambda m: ENV_PREFIX + m.group(1).upper(), exc.message) if given else exc.message
        raise ConfigError(named) from None
    return {k: v for k, v in settings.as_dict().items() if k in given}
