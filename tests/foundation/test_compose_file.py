"""compose.yaml checked without a Docker engine: the compose-spec schema (offline) and every reference."""

from __future__ import annotations

import copy
import importlib.util
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from edgetrace.services.launcher import compose
from edgetrace.services.launcher.compose import DEFAULT_FILE, load, reference_problems, validate

CONTRACT = {
    "model": "edgetrace.services.model",
    "pins": "edgetrace.services.pins",
    "sim": "edgetrace.sim",
    "arm": "edgetrace.services.arm",
    "view": "edgetrace.services.observe",
    "coordinator": "edgetrace.services.coordinator",
}
ONESHOTS = {"rig-check": "edgetrace.services.launcher.rigcheck"}


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return compose.read(DEFAULT_FILE, env={})


def _write(tmp_path: Path, doc: dict[str, Any]) -> Path:
    path = tmp_path / "compose.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _runnable(module: str) -> bool:
    """True if ``python -m module`` has something to run: a module, or a package with ``__main__``."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.submodule_search_locations is None:
        return spec is not None
    return importlib.util.find_spec(f"{module}.__main__") is not None


def test_the_real_compose_file_is_valid() -> None:
    assert validate(DEFAULT_FILE, env={}) == []


def test_services_run_the_contract_commands_and_are_importable(doc: dict[str, Any]) -> None:
    stack = load(DEFAULT_FILE, env={})
    assert set(stack.services) == {"router", *CONTRACT, *ONESHOTS}
    for name, module in CONTRACT.items():
        assert stack.services[name].command == ("python", "-m", module)
    for name, module in ONESHOTS.items():
        assert stack.services[name].command[:3] == ("python", "-m", module) and _runnable(module)
    assert [s.name for s in stack.oneshots(None)] == [s.name for s in stack.oneshots("sim")] == ["rig-check"]
    sim = [s.name for s in stack.select("sim")]
    assert sim == ["model", "pins", "sim", "coordinator"]
    missing = [s.command[2] for s in stack.select("sim") if not _runnable(s.command[2])]
    assert missing == [], f"compose.yaml names modules 'python -m' cannot run (yet): {missing}"
    assert [s.name for s in stack.select("rig")] == ["model", "pins", "arm", "coordinator"]


def test_router_is_the_pinned_official_image_published_on_loopback_only(doc: dict[str, Any]) -> None:
    router = doc["services"]["router"]
    image, tag = router["image"].split(":")
    assert image == "eclipse/zenoh" and tag[0].isdigit()
    assert router["ports"] == ["127.0.0.1:7447:7447"]
    assert "healthcheck" in router


def test_every_service_has_the_bus_env_one_blas_thread_and_a_healthcheck(doc: dict[str, Any]) -> None:
    for name in CONTRACT:
        spec = doc["services"][name]
        env = compose.environment(spec)
        assert env["EDGETRACE_ZENOH_CONNECT"] == "tcp/router:7447"
        assert env["EDGETRACE_RIG"] == "sim"
        assert all(env[v] == "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"))
        assert spec["healthcheck"]["test"][-1] == name, "the healthcheck waits for that service's liveliness"
    assert compose.environment(doc["services"]["model"])["EDGETRACE_MODEL_STORE_DIR"] == "/data/models"
    assert set(doc["volumes"]) == {"models", "results"}


def test_python_services_write_only_to_their_volumes_and_a_private_tmp(doc: dict[str, Any]) -> None:
    stack = load(DEFAULT_FILE, env={})
    for name in [*CONTRACT, *ONESHOTS]:
        spec = doc["services"][name]
        assert spec["read_only"] is True and spec["tmpfs"] == ["/tmp"], name
        assert compose.environment(spec)["MPLCONFIGDIR"].startswith("/tmp/"), name
        assert "HOME" not in compose.environment(spec), "nothing may need a writable HOME"
    coordinator = stack.services["coordinator"]
    assert coordinator.working_dir == "/data/results"
    assert any(m.target == "/data/results" for m in coordinator.mounts), "its working dir is a volume"


def test_plain_up_runs_the_rig_check_which_restarts_never(doc: dict[str, Any]) -> None:
    check = doc["services"]["rig-check"]
    assert check["restart"] == "no" and "profiles" not in check
    assert "healthcheck" not in check and not any(
        "rig-check" in compose.depends_on(s) for s in doc["services"].values()), "nothing waits for it"


def test_rig_name_comes_from_the_environment() -> None:
    stack = load(DEFAULT_FILE, env={"EDGETRACE_RIG": "irb120"})
    assert stack.services["model"].environment["EDGETRACE_RIG"] == "irb120"


def _broken(doc: dict[str, Any], change: str) -> dict[str, Any]:
    bad = copy.deepcopy(doc)
    services = bad["services"]
    if change == "unknown key":
        services["model"]["commandd"] = ["python", "-m", "edgetrace.services.model"]
    elif change == "undefined depends_on":
        services["pins"]["depends_on"]["camera"] = {"condition": "service_started"}
    elif change == "undeclared volume":
        services["pins"]["volumes"] = ["frames:/data/frames"]
    elif change == "env path outside every volume":
        services["pins"]["environment"]["EDGETRACE_PINS_DEVICE"] = "/data/videos/tap.mp4"
    elif change == "connect to no service":
        services["sim"]["environment"]["EDGETRACE_ZENOH_CONNECT"] = "tcp/zenohd:7447"
    elif change == "needs a profiled service":
        services["model"]["depends_on"]["sim"] = {"condition": "service_healthy"}
    elif change == "cycle":
        services["model"]["depends_on"]["coordinator"] = {"condition": "service_started"}
    elif change == "healthy without healthcheck":
        del services["pins"]["healthcheck"]
    elif change == "bad condition":
        services["sim"]["depends_on"]["router"]["condition"] = "service_ready"
    return bad


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ("unknown key", "commandd"),
        ("undefined depends_on", "no service named 'camera'"),
        ("undeclared volume", "named volume 'frames' is not declared"),
        ("env path outside every volume", "EDGETRACE_PINS_DEVICE"),
        ("connect to no service", "host 'zenohd' is no service"),
        ("needs a profiled service", "'sim' only runs with profiles ['sim']"),
        ("cycle", "cycle"),
        ("healthy without healthcheck", "'pins' has no healthcheck"),
        ("bad condition", "service_ready"),
    ],
)
def test_a_broken_copy_fails_validation(tmp_path: Path, doc: dict[str, Any], change: str, words: str) -> None:
    problems = validate(_write(tmp_path, _broken(doc, change)), env={})
    assert problems, f"{change} must fail validation"
    assert any(words in p for p in problems), problems


def test_schema_alone_misses_an_undefined_dependency_the_reference_check_catches(
    tmp_path: Path, doc: dict[str, Any]
) -> None:
    path = _write(tmp_path, _broken(doc, "undefined depends_on"))
    assert compose.schema_problems(path) == []
    assert reference_problems(compose.read(path, env={}), tmp_path)


def test_the_checker_cli_exits_nonzero_on_a_broken_file(tmp_path: Path, doc: dict[str, Any]) -> None:
    bad = _broken(_broken(doc, "unknown key"), "undefined depends_on")
    path = _write(tmp_path, bad)
    proc = subprocess.run(
        [sys.executable, "-m", "edgetrace.services.launcher.compose", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert "commandd" in proc.stderr and "camera" in proc.stderr
    good = subprocess.run(
        [sys.executable, "-m", "edgetrace.services.launcher.compose"], capture_output=True, text=True,
        timeout=60,
    )
    assert good.returncode == 0, good.stderr


def test_a_variable_without_default_must_be_set(tmp_path: Path) -> None:
    text = DEFAULT_FILE.read_text().replace("${EDGETRACE_RIG:-sim}", "${EDGETRACE_RIG}")
    path = tmp_path / "compose.yaml"
    path.write_text(text)
    assert any("EDGETRACE_RIG" in p for p in validate(path, env={}))
    assert validate(path, env={"EDGETRACE_RIG": "sim"}) == []


def test_services_start_after_what_they_depend_on_in_the_files_order_otherwise() -> None:
    from edgetrace.services.launcher.compose import start_order

    graph = {"coordinator": ["model", "pins"], "router": [], "pins": ["router"], "model": ["router"]}
    assert start_order(graph) == ["router", "pins", "model", "coordinator"]
