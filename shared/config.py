"""Typed settings read from the environment: one frozen dataclass per service, checked on construction.

Each field ``foo`` of a settings class with prefix ``EDGETRACE_PINS_`` is read from ``EDGETRACE_PINS_FOO``;
compose.yaml sets the same variables. Bad values raise ConfigError naming the variable.
"""

from __future__ import annotations

import dataclasses
import os
import types
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from edgetrace.shared.errors import ConfigError

T = TypeVar("T")


def from_env(cls: type[T], prefix: str, env: Mapping[str, str] | None = None, **overrides: Any) -> T:
    """Build settings ``cls`` from ``env`` (default os.environ); explicit ``overrides`` win."""
    env = os.environ if env is None else env
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    for field in dataclasses.fields(cls):  # type: ignore[arg-type]
        var = f"{prefix}{field.name.upper()}"
        if field.name in overrides:
            values[field.name] = overrides[field.name]
        elif var in env:
            values[field.name] = _parse(env[var], hints[field.name], var)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc


def _parse(text: str, hint: Any, var: str) -> Any:
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if text.strip().lower() in ("", "none", "null"):
            return None
        return _parse(text, args[0], var)
    if origin is Literal:
        choices = get_args(hint)
        if text not in choices:
            raise ConfigError(f"{var} must be one of {', '.join(map(str, choices))}; got {text!r} instead")
        return text
    if origin is tuple:
        (inner, *_rest) = get_args(hint)
        return tuple(_parse(t.strip(), inner, var) for t in text.split(",") if t.strip())
    try:
        if hint is bool:
            lowered = text.strip().lower()
            if lowered not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise ValueError(text)
            return lowered in ("1", "true", "yes", "on")
        if hint in (int, float, str):
            return hint(text)
        if origin is None and isinstance(hint, type):
            return hint(text)
    except ValueError:
        kind = getattr(hint, "__name__", hint)
        raise ConfigError(f"{var} must be a {kind}; got {text!r} instead") from None
    raise ConfigError(f"{var}: unsupported setting type {hint}")


def rig_name(env: Mapping[str, str] | None = None) -> str:
    """The rig this process serves or drives (``EDGETRACE_RIG``, default ``sim``)."""
    from edgetrace.shared.keys import check_name

    env = os.environ if env is None else env
    return check_name(env.get("EDGETRACE_RIG", "sim"), "EDGETRACE_RIG")


def setting_names(*classes: type) -> set[str]:
    """Every field name of these settings dataclasses, nested dataclass fields expanded (they share
    their parent's prefix, as the pins settings do)."""
    names: set[str] = set()
    for cls in classes:
        hints = get_type_hints(cls)
        for field in dataclasses.fields(cls):
            hint = hints[field.name]
            if dataclasses.is_dataclass(hint) and isinstance(hint, type):
                names |= setting_names(hint)
            else:
                names.add(field.name)
    return names
