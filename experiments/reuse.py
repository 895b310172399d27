"""A benchmark's results.json read back, so that a change is judged by retracing only the runs it can
reach: every other run is taken from the earlier report as it stands, and the new report says which runs
were traced and which were read back (``edgetrace robustness --reuse FILE --retrace LABELS``; several
``--reuse`` files join, a later one's run standing where two hold the same)."""

from __future__ import annotations

import json
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

from edgetrace.experiments.robustness import Draw, Result
from edgetrace.shared.errors import ConfigError

RunKey = tuple[str, str]
"""A run of the benchmark: its draw's label and its preset."""


@dataclass(frozen=True)
class Earlier:
    """The runs of an earlier benchmark, by (draw label, preset), and the command that traced them."""

    path: Path
    command: str
    runs: dict[RunKey, Result]


def load(path: Path) -> Earlier:
    """Read and check a results.json written by ``robustness.report``; ConfigError says what and where."""
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}", field="--reuse") from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path} is not a results.json (not JSON: {exc})", field="--reuse") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("runs"), list):
        raise ConfigError(f"{path} is not a results.json: it has no list of runs", field="--reuse")
    runs: dict[RunKey, Result] = {}
    for i, value in enumerate(doc["runs"]):
        result = _result(value, f"{path}: runs[{i}]", path)
        key = (result.draw.label, result.preset)
        if key in runs:
            raise ConfigError(f"{path}: runs[{i}] repeats {key[0]} {key[1]}", field="--reuse")
        runs[key] = result
    return Earlier(path=path, command=str(doc.get("command", "")), runs=runs)


def _result(value: Any, where: str, path: Path) -> Result:
    """One run of the results.json at ``path`` as a Result, marked as read back from there (unless it
    was read back already, from where it was traced)."""
    if not isinstance(value, dict) or not isinstance(value.get("draw"), dict):
        raise ConfigError(f"{where} is not a run (no draw)", field="--reuse")
    try:
        draw = Draw(**_fields_of(Draw, value["draw"], f"{where}.draw"))
        given = _fields_of(Result, {**value, "draw": draw}, where)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}", field="--reuse") from exc
    result = Result(**given)
    try:
        result.line_errors = [(str(kind), float(error)) for kind, error in result.line_errors]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}.line_errors holds something other than (kind, mm) pairs: {exc}",
                          field="--reuse") from exc
    result.reused_from = result.reused_from or str(path)
    result.plot = _picture(result, path.parent)
    return result


def _fields_of(kind: type, value: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The dataclass ``kind``'s fields from ``value`` (other keys, such as the derived ``ok``, ignored);
    a field without a default must be there."""
    out: dict[str, Any] = {}
    for f in fields(kind):
        if f.name in value:
            if not _is(value[f.name], str(f.type)):
                raise ConfigError(f"{where}.{f.name} is {value[f.name]!r}, not {f.type}", field="--reuse")
            out[f.name] = value[f.name]
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{where} has no {f.name!r}", field="--reuse")
    return out


_JSON_TYPES: dict[str, tuple[type, ...]] = {"int": (int,), "float": (int, float), "bool": (bool,),
                                             "str": (str,), "None": (type(None),)}


def _is(value: Any, annotation: str) -> bool:
    """Whether a JSON value fits a field annotated ``annotation`` ("float | None", "list[...]", "Draw")."""
    for part in (p.strip() for p in annotation.split("|")):
        if part.startswith("list["):
            if isinstance(value, list):
                return True
        elif part not in _JSON_TYPES:
            return True  # a nested dataclass, built and checked on its own
        elif isinstance(value, _JSON_TYPES[part]) and not (part != "bool" and isinstance(value, bool)):
            return not (isinstance(value, float) and not math.isfinite(value))
    return False


def _picture(result: Result, home: Path) -> str:
    """The run's picture: where it was drawn if it is still there, else the earlier report's copy among
    its worst runs, if it has one."""
    if Path(result.plot).exists():
        return result.plot
    copy = home / "worst" / f"{result.draw.label}_{result.preset}.png"
    return str(copy) if copy.exists() else result.plot


def kept(cases: Sequence[Draw], presets: Sequence[str], earlier: Sequence[Earlier],
         retrace: Collection[str]) -> dict[RunKey, Result]:
    """The runs asked for that are read back: every (draw, preset) an earlier benchmark traced (the last
    of ``earlier`` that has it), except the draws named in ``retrace``; a run drawn otherwise (another
    seed) is refused."""
    labels = {d.label for d in cases}
    unknown = sorted(set(retrace) - labels)
    if unknown:
        raise ConfigError(f"{', '.join(unknown)} are not draws of this benchmark (its labels run "
                          f"{min(labels)} … {max(labels)})", field="--retrace")
    out: dict[RunKey, Result] = {}
    for draw in cases:
        for name in presets:
            source = next((e for e in reversed(earlier) if (draw.label, name) in e.runs), None)
            if source is None or draw.label in retrace:
                continue
            old = source.runs[(draw.label, name)]
            if old.draw != draw:
                raise ConfigError(f"{source.path}: {draw.label} {name} was drawn otherwise ({old.draw}) "
                                  f"than this benchmark draws it ({draw})", field="--reuse")
            out[(draw.label, name)] = old
    return out
