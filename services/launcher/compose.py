"""compose.yaml as the local launcher reads it: services with their command, environment, volumes,
profiles and dependencies, checked so that every reference resolves.

The compose-spec schema (``check-jsonschema --builtin-schema vendor.compose-spec``) catches unknown keys
and wrong types; it cannot see a ``depends_on`` naming no service, a named volume never declared, an
environment path outside every mount, or ``${VAR}`` with no default. ``reference_problems`` checks those.

    python -m edgetrace.services.launcher.compose [compose.yaml]     # both checks; exit 1 with every problem
"""

from __future__ import annotations

import argparse
import dataclasses
import graphlib
import os
import re
import shlex
import subprocess
import sys
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import yaml

from edgetrace.shared.errors import ConfigError
from edgetrace.shared.locations import COMPOSE_FILE

DEFAULT_FILE = COMPOSE_FILE  # inside the package: the checkout's compose.yaml, or the wheel's copy of it
ROUTER = "router"
DATA_ROOT = "/data"
CONDITIONS = ("service_started", "service_healthy", "service_completed_successfully")
_VAR = re.compile(r"\$(?:\$|\{(?P<braced>[^}]*)\}|(?P<bare>[A-Za-z_][A-Za-z0-9_]*))")
_BRACED = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:?[-?+])(?P<arg>.*))?$", re.S)
_PROFILE = re.compile(r"^[a-zA-Z0-9][a-zA-Z0-9_.-]*$")
_ENDPOINT = re.compile(r"^(?:tcp|udp|tls|quic|ws)/(?P<host>[^:/\[\]]+):(?P<port>\d+)$")


@dataclasses.dataclass(frozen=True)
class Mount:
    """A volume of a service: a named volume or a host path (relative to the compose file) at ``target``."""

    source: str
    target: str

    @property
    def named(self) -> bool:
        return not self.source.startswith((".", "/", "~"))


@dataclasses.dataclass(frozen=True)
class Service:
    """One service as the launcher runs it; ``tmpfs`` targets are private scratch folders, and a service
    with ``restart: "no"`` given is a one-shot check (runs to its end, announces no liveliness token)."""

    name: str
    command: tuple[str, ...]
    environment: Mapping[str, str]
    depends_on: tuple[str, ...]
    profiles: tuple[str, ...]
    mounts: tuple[Mount, ...]
    image: str | None
    restart: str | None = None
    working_dir: str | None = None
    tmpfs: tuple[str, ...] = ()

    @property
    def oneshot(self) -> bool:
        return self.restart == "no"

    def enabled(self, profiles: Collection[str]) -> bool:
        """Compose's rule: a service without profiles always runs, one with profiles when one is active."""
        return not self.profiles or any(p in profiles for p in self.profiles)


@dataclasses.dataclass(frozen=True)
class Compose:
    path: Path
    services: Mapping[str, Service]
    volumes: frozenset[str]

    @property
    def profiles(self) -> set[str]:
        return {p for s in self.services.values() for p in s.profiles}

    def select(self, profile: str | None) -> list[Service]:
        """The long-running services ``profile`` starts (the router and one-shots excluded), dependencies
        before dependants."""
        return [s for s in self._enabled(profile) if not s.oneshot]

    def oneshots(self, profile: str | None) -> list[Service]:
        """The one-shot services (``restart: "no"``) ``profile`` runs."""
        return [s for s in self._enabled(profile) if s.oneshot]

    def _enabled(self, profile: str | None) -> list[Service]:
        if profile is not None and profile not in self.profiles:
            raise ConfigError(
                f"profile must be one of {sorted(self.profiles)}; got {profile!r} instead", field="profile"
            )
        active = {profile} if profile else set()
        chosen = [s for s in self.services.values() if s.name != ROUTER and s.enabled(active)]
        return _topological(chosen)


def load(path: Path | str = DEFAULT_FILE, env: Mapping[str, str] | None = None) -> Compose:
    """Read, interpolate and check ``path``; raise ConfigError listing every problem found."""
    path = Path(path)
    doc = read(path, env)
    problems = reference_problems(doc, path.parent)
    if problems:
        raise ConfigError(f"{path}: " + "; ".join(problems))
    services = {name: _service(name, spec) for name, spec in doc["services"].items()}
    return Compose(path=path, services=services, volumes=frozenset(doc.get("volumes") or {}))


def read(path: Path, env: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The YAML document of ``path`` with ``${VAR}`` / ``${VAR:-default}`` interpolated from ``env``."""
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"{path} must be a mapping with a 'services' key; got {type(doc).__name__}")
    missing: list[str] = []
    result = _interpolate(doc, os.environ if env is None else env, missing)
    if missing:
        raise ConfigError(f"{path}: variables without a default and not set: {sorted(set(missing))}")
    return result


def reference_problems(doc: Mapping[str, Any], base: Path) -> list[str]:
    """Every reference of the (interpolated) document that does not resolve, one sentence each."""
    services = doc.get("services")
    if not isinstance(services, dict) or not services:
        return ["services must be a non-empty mapping"]
    volumes = set(doc.get("volumes") or {})
    problems: list[str] = []
    used_volumes: set[str] = set()
    for name, spec in services.items():
        where = f"services.{name}"
        if not isinstance(spec, dict):
            problems.append(f"{where} must be a mapping")
            continue
        problems += _depends_problems(name, spec, services)
        problems += _profile_problems(name, spec)
        mounts, mount_problems = _mounts(where, spec.get("volumes") or [])
        problems += mount_problems
        for mount in mounts:
            if mount.named:
                used_volumes.add(mount.source)
                if mount.source not in volumes:
                    problems.append(
                        f"{where}.volumes: named volume {mount.source!r} is not declared "
                        f"under the top-level volumes ({sorted(volumes)})"
                    )
        problems += _env_problems(where, spec, mounts, services, base)
        if name != ROUTER and not spec.get("command"):
            problems.append(f"{where}.command must be given (the launcher runs it)")
    problems += [f"volumes.{v} is declared but no service mounts it" for v in sorted(volumes - used_volumes)]
    problems += _cycle_problems(services)
    return problems


def schema_problems(path: Path) -> list[str]:
    """The compose-spec schema check, offline (check-jsonschema's vendored schema)."""
    cmd = [sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode == 0:
        return []
    out = (proc.stdout + proc.stderr).strip()
    return [line.strip() for line in out.splitlines() if line.strip()] or [
        f"check-jsonschema exited {proc.returncode}"
    ]


def validate(path: Path | str = DEFAULT_FILE, env: Mapping[str, str] | None = None) -> list[str]:
    """Schema and reference problems of ``path`` (empty when it is valid)."""
    path = Path(path)
    problems = schema_problems(path)
    try:
        problems += reference_problems(read(path, env), path.parent)
    except ConfigError as exc:
        problems.append(str(exc))
    return problems


def depends_on(spec: Mapping[str, Any]) -> dict[str, str]:
    """``depends_on`` in either compose form, as {service: condition}."""
    deps = spec.get("depends_on") or {}
    if isinstance(deps, list):
        return {str(d): "service_started" for d in deps}
    return {str(k): str((v or {}).get("condition", "service_started")) for k, v in deps.items()}


def _required(spec: Mapping[str, Any], dep: str) -> bool:
    """False for ``required: false`` dependencies (compose skips them when they are not enabled)."""
    deps = spec.get("depends_on") or {}
    return not isinstance(deps, dict) or bool((deps.get(dep) or {}).get("required", True))


def environment(spec: Mapping[str, Any]) -> dict[str, str]:
    """``environment`` in either compose form, values as strings (compose's own conversion)."""
    env = spec.get("environment") or {}
    if isinstance(env, list):
        pairs = (str(item).split("=", 1) for item in env)
        return {p[0]: p[1] if len(p) > 1 else "" for p in pairs}
    return {str(k): _scalar(v) for k, v in env.items()}


def _scalar(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _service(name: str, spec: Mapping[str, Any]) -> Service:
    command = spec.get("command") or ()
    mounts, _ = _mounts(name, spec.get("volumes") or [])
    return Service(
        name=name,
        command=tuple(shlex.split(command) if isinstance(command, str) else (str(c) for c in command)),
        environment=environment(spec),
        depends_on=tuple(depends_on(spec)),
        profiles=tuple(str(p) for p in spec.get("profiles") or ()),
        mounts=tuple(mounts),
        image=spec.get("image"),
        restart=None if spec.get("restart") is None else str(spec["restart"]),
        working_dir=spec.get("working_dir"),
        tmpfs=tuple(str(t).split(":", 1)[0] for t in _listed(spec.get("tmpfs"))),
    )


def _listed(value: Any) -> list[Any]:
    """A compose field that is one string or a list of them, as a list."""
    if value is None:
        return []
    return [value] if isinstance(value, str) else list(value)


def _mounts(where: str, entries: list[Any]) -> tuple[list[Mount], list[str]]:
    mounts: list[Mount] = []
    problems: list[str] = []
    for entry in entries:
        if isinstance(entry, dict):
            source, target = str(entry.get("source", "")), str(entry.get("target", ""))
        else:
            source, _, rest = str(entry).partition(":")
            target = rest.split(":", 1)[0]
        if not source or not target.startswith("/"):
            problems.append(f"{where}.volumes: {entry!r} must be SOURCE:/absolute/target")
            continue
        mounts.append(Mount(source, target))
    return mounts, problems


def _depends_problems(name: str, spec: Mapping[str, Any], services: Mapping[str, Any]) -> list[str]:
    problems = []
    own = set(spec.get("profiles") or ())
    for dep, condition in depends_on(spec).items():
        where = f"services.{name}.depends_on.{dep}"
        if dep == name:
            problems.append(f"{where}: a service cannot depend on itself")
        elif dep not in services:
            problems.append(f"{where}: no service named {dep!r} (services: {sorted(services)})")
            continue
        if condition not in CONDITIONS:
            problems.append(f"{where}.condition must be one of {list(CONDITIONS)}; got {condition!r}")
        target = services[dep] if isinstance(services[dep], dict) else {}
        if condition == "service_healthy" and not target.get("healthcheck"):
            problems.append(f"{where}: waits for service_healthy but {dep!r} has no healthcheck")
        theirs = set(target.get("profiles") or ())
        if theirs and (not own or not own <= theirs) and _required(spec, dep):
            problems.append(
                f"{where}: {dep!r} only runs with profiles {sorted(theirs)} "
                f"but {name!r} runs with {sorted(own) or 'no profile'}"
            )
    return problems


def _profile_problems(name: str, spec: Mapping[str, Any]) -> list[str]:
    profiles = spec.get("profiles") or []
    if not isinstance(profiles, list):
        return [f"services.{name}.profiles must be a list of names"]
    return [
        f"services.{name}.profiles: {p!r} must match {_PROFILE.pattern}"
        for p in profiles
        if not _PROFILE.match(str(p))
    ]


def _env_problems(
    where: str, spec: Mapping[str, Any], mounts: list[Mount], services: Mapping[str, Any], base: Path
) -> list[str]:
    problems = []
    env = environment(spec)
    targets = [m.target for m in mounts]
    for var, value in env.items():
        if value.startswith(DATA_ROOT + "/") and not any(_under(value, t) for t in targets):
            problems.append(
                f"{where}.environment.{var}: {value!r} is not under any volume of the service "
                f"({targets or 'none mounted'})"
            )
    for endpoint in filter(None, env.get("EDGETRACE_ZENOH_CONNECT", "").split(",")):
        match = _ENDPOINT.match(endpoint.strip())
        if not match:
            problems.append(
                f"{where}.environment.EDGETRACE_ZENOH_CONNECT: {endpoint!r} must look like tcp/router:7447"
            )
        elif not _is_address(match.group("host")) and match.group("host") not in services:
            problems.append(
                f"{where}.environment.EDGETRACE_ZENOH_CONNECT: host {match.group('host')!r} "
                f"is no service of this file"
            )
        elif match.group("host") in services and match.group("host") not in depends_on(spec):
            problems.append(
                f"{where}.environment.EDGETRACE_ZENOH_CONNECT: connects to "
                f"{match.group('host')!r} but does not depend on it"
            )
    env_files = spec.get("env_file") or []
    for env_file in [env_files] if isinstance(env_files, str) else env_files:
        file = env_file.get("path") if isinstance(env_file, dict) else env_file
        if not (base / str(file)).is_file():
            problems.append(f"{where}.env_file: {file!r} does not exist beside the compose file")
    return problems


def _cycle_problems(services: Mapping[str, Any]) -> list[str]:
    graph = {
        n: [d for d in depends_on(s) if d in services] for n, s in services.items() if isinstance(s, dict)
    }
    try:
        start_order(graph)
    except graphlib.CycleError as exc:
        return [f"depends_on has a cycle: {' -> '.join(reversed(exc.args[1]))}"]
    return []


def start_order(graph: Mapping[str, list[str]]) -> list[str]:
    """The services of ``graph`` (name → the names it depends on) with every one after its dependencies,
    in the graph's own order among those that are ready together; graphlib.CycleError on a cycle."""
    position = {name: i for i, name in enumerate(graph)}
    sorter = graphlib.TopologicalSorter(graph)
    sorter.prepare()
    order: list[str] = []
    while sorter.is_active():
        ready = sorted(sorter.get_ready(), key=lambda n: position.get(n, len(position)))
        order += [n for n in ready if n in position]
        sorter.done(*ready)
    return order


def _topological(chosen: list[Service]) -> list[Service]:
    by_name = {s.name: s for s in chosen}
    graph = {s.name: [d for d in s.depends_on if d in by_name] for s in chosen}
    try:
        return [by_name[n] for n in start_order(graph)]
    except graphlib.CycleError as exc:
        raise ConfigError(f"depends_on has a cycle: {' -> '.join(reversed(exc.args[1]))}") from None


def _interpolate(value: Any, env: Mapping[str, str], missing: list[str]) -> Any:
    if isinstance(value, dict):
        return {k: _interpolate(v, env, missing) for k, v in value.items()}
    if isinstance(value, list):
        return [_interpolate(v, env, missing) for v in value]
    if not isinstance(value, str):
        return value

    def one(match: re.Match[str]) -> str:
        if match.group(0) == "$$":
            return "$"
        if match.group("bare"):
            return _lookup(match.group("bare"), None, None, env, missing)
        parts = _BRACED.match(match.group("braced") or "")
        if not parts:
            raise ConfigError(f"bad interpolation {match.group(0)!r}")
        return _lookup(parts.group("name"), parts.group("op"), parts.group("arg"), env, missing)

    return _VAR.sub(one, value)


def _lookup(name: str, op: str | None, arg: str | None, env: Mapping[str, str], missing: list[str]) -> str:
    value = env.get(name)
    empty = value is None or (value == "" and op is not None and op.startswith(":"))
    if op in ("-", ":-"):
        return (arg or "") if empty else str(value)
    if op in ("+", ":+"):
        return "" if empty else (arg or "")
    if op in ("?", ":?") and empty:
        raise ConfigError(f"variable {name} is required: {arg or 'not set'}")
    if value is None:
        missing.append(name)
        return ""
    return value


def _under(path: str, target: str) -> bool:
    return path == target or path.startswith(target.rstrip("/") + "/")


def _is_address(host: str) -> bool:
    return host == "localhost" or bool(re.match(r"^\d{1,3}(\.\d{1,3}){3}$", host))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Check compose.yaml: the compose-spec schema and references."
    )
    parser.add_argument("file", nargs="?", type=Path, default=DEFAULT_FILE)
    args = parser.parse_args(argv)
    problems = validate(args.file)
    for problem in problems:
        print(f"{args.file}: {problem}", file=sys.stderr)
    if not problems:
        print(f"{args.file}: valid")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
