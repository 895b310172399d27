"""The layers stay apart: every module's imports (read with ast, including imports inside functions)
against the rules of the architecture. Every layer is a subpackage of edgetrace (edgetrace.shared, ...);
test_packaging.py checks that none is imported by its bare name.

    shared        imports no service, no sim, no experiments
    sim           imports shared only (no service, no experiments)
    services/X    imports shared, itself, and only the documented client modules of another service;
                  never sim or experiments (the pins service and the arm bridge run on the real rig);
                  the observer (an offline tool too) also the in-process parts it replays (OFFLINE_TOOLS)
    experiments   may import anything (in-process runs of sim + pins + model + the policy)
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NAMESPACE = "edgetrace"
PACKAGES = ("shared", "sim", "services", "experiments")
CLIENT_MODULES = {
    "edgetrace.services.model.client": "the model server's client",
    "edgetrace.services.model.results": "what the model's client returns",
    "edgetrace.services.launcher.stack": "starting a local stack for a CLI run",
    "edgetrace.services.observe.cli": "the observing options of edgetrace run (--view, --record)",
    "edgetrace.services.launcher.restart": "the restart policy a local stack's supervisor takes",
    "edgetrace.services.model.faults": "the corrupted-model-file suite (make chaos runs it)",
    "edgetrace.services.model.synthetic": "synthetic taps of a known edge, for tests and campaigns",
    "edgetrace.services.coordinator.record": "reading a saved run record",
    "edgetrace.services.model.dissimilarity": "where a line's taps best match a reference tap (a pure "
                                              "function: corner_start's reread uses it in the coordinator)",
}
# The observer is an offline tool over recordings as well as a live view: it rebuilds the run record and
# its figure, re-runs the pin extractor on recorded frames and the model in process (edgetrace replay).
OFFLINE_TOOLS = {"edgetrace.services.observe": (
    "edgetrace.services.coordinator.record", "edgetrace.services.coordinator.plot",
    "edgetrace.services.coordinator.core", "edgetrace.services.coordinator.presets",
    "edgetrace.services.coordinator.trace",
    "edgetrace.services.pins.extract", "edgetrace.services.pins.settings",
    "edgetrace.services.model.online", "edgetrace.services.model.settings")}


def _modules() -> Iterator[tuple[str, Path]]:
    """Every module of the four folders, by its installed name (``edgetrace.shared.keys``)."""
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            yield ".".join((NAMESPACE, *(p for p in parts if p != "__init__"))), path


def imports_of(path: Path) -> set[str]:
    """Every module name ``path`` imports, absolute (relative imports resolved), at any depth."""
    package = ".".join((NAMESPACE, *path.relative_to(ROOT).parts[:-1]))
    return imports_in(path.read_text(), package, str(path))


def imports_in(source: str, package: str, filename: str = "<source>") -> set[str]:
    tree = ast.parse(source, filename=filename)
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def _owner(module: str) -> str:
    """The layer, or for services the service package (``edgetrace.services.model``); top-level tool modules
    of ``services`` (the CLI, the bench harness) count as their own owners."""
    parts = module.split(".")
    if parts[1] == "services" and len(parts) > 3:
        return ".".join(parts[:3])
    return module if parts[1] == "services" else ".".join(parts[:2])


def _is_client(imported: str) -> bool:
    """A client module, or a name imported from one."""
    return any(imported == c or imported.startswith(c + ".") for c in CLIENT_MODULES)


def violation(module: str, imported: str) -> str | None:
    """Why ``module`` may not import ``imported``, or None if it may."""
    inside = imported.split(".")
    if inside[0] != NAMESPACE or len(inside) < 2 or inside[1] not in PACKAGES:
        return None
    top, layer = inside[1], module.split(".")[1]
    if layer == "experiments":
        return None
    if layer == "shared":
        return None if top == "shared" else "shared must not use services, sim or experiments"
    if layer == "sim":
        return None if top in ("shared", "sim") else "sim may use only shared"
    if top in ("sim", "experiments"):
        return "a service runs on the real rig: it must not use sim or experiments"
    mine, theirs = _owner(module), _owner(imported)
    if top == "shared" or theirs == mine or len(module.split(".")) == 3:
        return None
    if theirs == f"{NAMESPACE}.services" or _is_client(imported):
        return None
    if any(imported == m or imported.startswith(m + ".") for m in OFFLINE_TOOLS.get(mine, ())):
        return None
    if any(c.startswith(imported + ".") for c in CLIENT_MODULES):
        return None  # "from edgetrace.services.model import client"-style parents of a client module
    return f"{theirs} internals are not a documented client module ({sorted(CLIENT_MODULES)})"


def test_every_module_keeps_to_its_layer() -> None:
    broken = [f"{module} imports {imported}: {why}"
              for module, path in _modules() for imported in sorted(imports_of(path))
              if (why := violation(module, imported)) is not None]
    assert not broken, "\n".join(broken)


def test_the_coordinator_service_reaches_the_model_only_through_its_client() -> None:
    seen = {imported for module, path in _modules() if module.startswith("edgetrace.services.coordinator")
            for imported in imports_of(path) if imported.startswith("edgetrace.services.model")}
    assert all(_is_client(i) or i == "edgetrace.services.model" for i in seen), sorted(seen)


@pytest.mark.parametrize(("module", "imported", "allowed"), [
    ("edgetrace.shared.bus", "edgetrace.services.model.online", False),
    ("edgetrace.shared.bus", "edgetrace.sim.rig", False),
    ("edgetrace.sim.rig", "edgetrace.services.pins.extract", False),
    ("edgetrace.sim.rig", "edgetrace.shared.rig_messages", True),
    ("edgetrace.services.pins.server", "edgetrace.sim.rig", False),
    ("edgetrace.services.arm.bridge", "edgetrace.sim.sim_arm", False),
    ("edgetrace.services.coordinator.runner", "edgetrace.services.model.online", False),
    ("edgetrace.services.coordinator.runner", "edgetrace.services.pins.extract", False),
    ("edgetrace.services.coordinator.runner", "edgetrace.services.model.client", True),
    ("edgetrace.services.coordinator.runner", "edgetrace.experiments.local", False),
    ("edgetrace.experiments.local", "edgetrace.sim.rig", True),
    ("edgetrace.services.cli", "edgetrace.services.model.cli", True),
    ("edgetrace.services.observe.replay", "edgetrace.services.model.online", True),
    ("edgetrace.services.observe.observer", "edgetrace.services.model.server", False),
])
def test_the_rules_themselves(module: str, imported: str, allowed: bool) -> None:
    assert (violation(module, imported) is None) is allowed


def test_relative_and_nested_imports_are_seen() -> None:
    source = "def f():\n    from ..model import online\n    import edgetrace.sim.rig\n"
    found = imports_in(source, "edgetrace.services.coordinator")
    assert {"edgetrace.services.model.online", "edgetrace.sim.rig"} <= found
