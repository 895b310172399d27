"""Generated protocol artefacts: one JSON Schema per message (docs/schema/*.json) and the generated
sections of docs/protocol.md, both from ``shared/protocol.py`` and the msgspec types, so neither is kept by
hand. ``edgetrace schema`` writes them; ``stale`` lists what differs from the code (a test fails then).
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path
from typing import Any

import msgspec
import msgspec.inspect as mi

from edgetrace.shared import errors
from edgetrace.shared.messages import Message
from edgetrace.shared.protocol import ENDPOINTS, SELECTORS, Endpoint, message_types

DIALECT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_DIR = Path("docs/schema")
DOC = Path("docs/protocol.md")
SECTIONS = ("keys", "endpoints", "messages", "errors")
_BEGIN = "<!-- BEGIN GENERATED {name} (edgetrace schema): edit shared/protocol.py, not this -->"
_END = "<!-- END GENERATED {name} -->"

# Units of fields whose name does not end in one (_mm, _rad, _s).
UNITS = {
    "taxels": "px",
    "dissimilarity": "px",
    "sigma_n": "px",
    "sigma_f": "px",
    "phi": "latent, no unit",
    "l_phi": "latent, no unit",
    "log_sigma_f": "ln px",
    "log_l_r": "ln mm",
    "log_l_phi": "ln of latent",
    "log_density": "ln of a density",
    "image": "grey level",
    "v": "schema version (see Versions)",
}
_DURATIONS = {"timeout_s", "wall_s"}

# dtype and shape of every Array field (k taps of a line or batch, n taps of a model, P = 127 pins).
ARRAYS = {
    "taxels": "float [2P = 254]: dx of the P pins, then dy, at the press's peak (dwell mean − end frames)",
    "AddLineRequest.taxels": "float [k, 254], k ≥ 2 taps along the line",
    "PredictBatchRequest.taxels": "float [k, 254]",
    "ModelDocument.taxels": "float64 [n, 254]; row 0 is the reference tap",
    "positions_mm": "float [k], strictly increasing along the line",
    "LineReply.r_mm": "float64 [k]: each tap's label r = position − edge",
    "LabelsReply.r_mm": "float64 [k]: each tap's label r = position − edge",
    "predicted_r_mm": "float64 [k]: the model's r for taps within `predict_within_mm` of the edge, NaN "
                      "elsewhere",
    "ModelDocument.r_mm": "float64 [n]",
    "dissimilarity": "float64 [k]: each tap's distance to the reference tap",
    "PredictionBatchReply.r_mm": "float64 [k], row i for tap i",
    "PredictionBatchReply.phi": "float64 [k]",
    "PredictionBatchReply.r_sd_mm": "float64 [k]",
    "PredictionBatchReply.log_density": "float64 [k]",
    "line": "int [n]: each tap's index into `lines`, −1 for the reference",
    "image": "uint8 [H, W]",
    "outline_mm": "float [N, 2]: closed counter-clockwise outline, x then y",
    "start_mm": "float [2]: where a run starts",
}


def to_json_form(value: Any) -> Any:
    """A decoded msgpack value as the JSON value the schemas describe: bytes become base64 text."""
    if isinstance(value, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, dict):
        return {k: to_json_form(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json_form(v) for v in value]
    return value


def message_schema(kind: type[Message]) -> dict[str, Any]:
    """The JSON Schema of ``kind`` as a sender must write it: msgspec's schema, with no extra fields
    allowed (receivers ignore unknown fields, but a sender's typo is then caught by validation)."""
    schema = msgspec.json.schema(kind)
    for definition in schema.get("$defs", {}).values():
        if definition.get("type") == "object":
            definition["additionalProperties"] = False
    return {"$schema": DIALECT, **schema}


def schema_files() -> dict[str, str]:
    """File name → text of every schema file, as ``edgetrace schema`` writes them."""
    return {f"{kind.__name__}.json": json.dumps(message_schema(kind), indent=2, ensure_ascii=False) + "\n"
            for kind in message_types()}


def render_doc(text: str) -> str:
    """``text`` (docs/protocol.md) with each generated section replaced by its current content."""
    for name in SECTIONS:
        begin, end = _BEGIN.format(name=name), _END.format(name=name)
        pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
        match = pattern.search(text)
        if match is None:
            raise errors.ConfigError(f"protocol document has no generated section {name!r} "
                                     f"(a line {begin!r} and, later, {end!r})")
        text = f"{text[:match.start()]}{begin}\n{_GENERATORS[name]()}\n{end}{text[match.end():]}"
    return text


def write(out_dir: Path = SCHEMA_DIR, doc: Path | None = DOC) -> list[Path]:
    """Write every schema file into ``out_dir`` (removing stale ones) and regenerate ``doc``'s sections;
    return the files that changed."""
    out_dir.mkdir(parents=True, exist_ok=True)
    changed: list[Path] = []
    wanted = schema_files()
    for old in sorted(out_dir.glob("*.json")):
        if old.name not in wanted:
            old.unlink()
            changed.append(old)
    for name, text in wanted.items():
        path = out_dir / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
            changed.append(path)
    if doc is not None:
        current = doc.read_text()
        rendered = render_doc(current)
        if rendered != current:
            doc.write_text(rendered)
            changed.append(doc)
    return changed


def stale(out_dir: Path = SCHEMA_DIR, doc: Path | None = DOC) -> list[str]:
    """What ``write`` would change, one line each (empty when the shipped files match the code)."""
    wanted = schema_files()
    present = {p.name for p in out_dir.glob("*.json")} if out_dir.is_dir() else set()
    problems = [f"{out_dir / n}: not generated from any message (remove it)"
                for n in sorted(present - set(wanted))]
    for name, text in wanted.items():
        path = out_dir / name
        if not path.exists():
            problems.append(f"{path}: missing")
        elif path.read_text() != text:
            problems.append(f"{path}: differs from the code")
    if doc is not None and render_doc(doc.read_text()) != doc.read_text():
        problems.append(f"{doc}: a generated section differs from the code")
    return problems


def _keys_table() -> str:
    rows = ["| Key expression | Kind | Served by | Request → reply | Side effects "
            "| A wildcard or payload-less query gets |", "|---|---|---|---|---|---|"]
    for e in ENDPOINTS:
        rows.append(f"| `{e.pattern()}` | {e.kind} | {e.server} | {_exchange(e)} "
                    f"| {e.side_effect or 'none'} | {_wildcard(e)} |")
    for selector, what in SELECTORS.items():
        rows.append(f"| `{selector()}` | selector | — | — | none | {what} |")
    return "\n".join(rows)


def _exchange(e: Endpoint) -> str:
    if e.kind == "queryable":
        return f"{_link(e.request)} → {_link(e.reply)}"
    if e.kind == "publication":
        return f"publishes {_link(e.reply)}"
    return "token (no payload)"


def _wildcard(e: Endpoint) -> str:
    """What a query with a wildcard or with no payload gets, by the agreed contract."""
    if e.kind == "publication":
        return "not a queryable: subscribe (wildcards match, e.g. `rig/*`)"
    if e.kind == "liveliness":
        return "`edgetrace/@v1/@alive/**` lists every token"
    if e.side_effect:
        return "refused with `bad_message` (field `key` or `payload`): nothing happens"
    assert e.request is not None
    default = _default_request(e.request)
    if e.keyed:
        return f"a wildcard: `invalid_name` (the key must name one {e.keyed}); no payload: {default}"
    return f"answered by every server the expression reaches; no payload: {default}"


def _default_request(kind: type[Message]) -> str:
    required = [f.name for f in mi.type_info(kind).fields if f.required]  # type: ignore[attr-defined]
    if required:
        return f"`bad_message` (field `{required[0]}`)"
    return f"the same as {kind.__name__} with its defaults"


def _endpoints() -> str:
    parts = []
    for e in ENDPOINTS:
        lines = [f"#### `{e.pattern()}`", "", f"{e.summary[0].upper()}{e.summary[1:]}.", ""]
        lines.append(f"- {e.kind}, served by {e.server}: {_exchange(e)}")
        if e.kind == "queryable":
            lines.append(f"- side effects: {e.side_effect or 'none (read-only)'}")
            lines.append(f"- wildcard or no payload: {_wildcard(e)}")
            lines.append("- errors:")
            lines.append("  - `bad_message`: the request does not decode or validate (`field` names it)")
            lines.extend(f"  - `{code}`: {when}" for code, when in e.errors)
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def _messages() -> str:
    parts = []
    for kind in _all_structs():
        info = mi.type_info(kind)
        doc = " ".join((kind.__doc__ or "").split()).replace("``", "`")
        head = f"### {kind.__name__}\n\n" + (f"{doc}\n\n" if doc else "")
        head += f"Schema: [{kind.__name__}.json](schema/{kind.__name__}.json)\n\n" if (
            kind in message_types()) else "Carried inside other messages (see their schema files).\n\n"
        rows = ["| Field | Type | Default | Unit, shape |", "|---|---|---|---|"]
        for f in info.fields:  # type: ignore[attr-defined]
            rows.append(f"| `{f.name}` | {_type(f.type)} | {_default(f)} | {_unit(kind.__name__, f.name)} |")
        parts.append(head + "\n".join(rows))
    return "\n\n".join(parts)


def _all_structs() -> list[type]:
    """Every documented message and every struct inside one, each once, messages first."""
    found: list[type] = list(message_types())
    for t in mi.multi_type_info(message_types()):
        _collect(t, found)
    return found


def _collect(t: mi.Type, found: list[type]) -> None:
    if isinstance(t, mi.Metadata):
        _collect(t.type, found)
    elif isinstance(t, mi.StructType):
        if t.cls not in found:
            found.append(t.cls)
        for f in t.fields:
            _collect(f.type, found)
    elif isinstance(t, mi.ListType | mi.DictType | mi.UnionType):
        for sub in _children(t):
            _collect(sub, found)


def _children(t: mi.Type) -> tuple[mi.Type, ...]:
    if isinstance(t, mi.ListType):
        return (t.item_type,)
    if isinstance(t, mi.DictType):
        return (t.key_type, t.value_type)
    if isinstance(t, mi.UnionType):
        return t.types
    return ()


def _type(t: mi.Type) -> str:
    names = {mi.FloatType: "float", mi.IntType: "int", mi.BoolType: "bool", mi.StrType: "str",
             mi.NoneType: "nil", mi.AnyType: "any", mi.BytesType: "bytes (msgpack bin)"}
    if isinstance(t, mi.Metadata):
        return _type(t.type)
    if isinstance(t, mi.StructType):
        return _link(t.cls)
    if isinstance(t, mi.ListType):
        return f"list of {_type(t.item_type)}"
    if isinstance(t, mi.DictType):
        return f"map of {_type(t.key_type)} → {_type(t.value_type)}"
    if isinstance(t, mi.UnionType):
        return " or ".join(_type(s) for s in t.types)
    if isinstance(t, mi.LiteralType):
        return " or ".join(f'"{v}"' for v in t.values)
    return names[type(t)]


def _default(f: mi.Field) -> str:
    if f.required:
        return "required"
    if f.default_factory is not msgspec.NODEFAULT:
        return f"`{json.dumps(to_json_form(f.default_factory()))}`"
    if f.default is None:
        return "nil"
    return f"`{json.dumps(f.default)}`"


def _unit(struct: str, name: str) -> str:
    shape = ARRAYS.get(f"{struct}.{name}") or ARRAYS.get(name)
    if name.endswith("_mm"):
        unit = "mm"
    elif name.endswith("_rad"):
        unit = "rad"
    elif name.endswith("_s"):
        unit = "s" if name in _DURATIONS else "s (Unix time)"
    else:
        unit = UNITS.get(name, "")
    return "; ".join(p for p in (unit, shape) if p)


def _errors() -> str:
    rows = ["| Code | Error class (shared/errors.py) | Meaning |", "|---|---|---|"]
    for line in (errors.__doc__ or "").splitlines():
        match = re.search(r"(\w+)\s+code (?:\"(\w+)\"|(of the peer))\s*(.*)$", line)
        if match:
            code = f"`{match.group(2)}`" if match.group(2) else "the peer's"
            rows.append(f"| {code} | `{match.group(1)}` | {match.group(4) or 'any other refusal'} |")
    return "\n".join(rows)


def _link(kind: type | None) -> str:
    return "—" if kind is None else f"[{kind.__name__}](#{kind.__name__.lower()})"


_GENERATORS = {"keys": _keys_table, "endpoints": _endpoints, "messages": _messages, "errors": _errors}
