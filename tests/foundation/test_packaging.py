"""One installed package, edgetrace: no module imports or runs shared/services/sim/experiments by their bare
names, and the wheel holds only ``edgetrace`` — every module and data file of the four folders, plus the
compose file and router ACL the launcher reads — so ``edgetrace up`` and ``down`` run a real stack from a
non-editable install, outside the checkout, with the bare names not importable at all."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import venv
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

import edgetrace
from edgetrace.services import bench, cli
from edgetrace.services.launcher import compose
from edgetrace.shared.router import free_port

ROOT = Path(__file__).resolve().parents[2]
BARE = ("shared", "services", "sim", "experiments")
PYTHON_FOLDERS = (*BARE, "tests", "docs")
# every file that starts a Python module by name, and the launcher's command tables
COMMAND_FILES = ("compose.yaml", "compose.secure.yaml", "Dockerfile", "Makefile", ".ci/run", "README.md",
                 *(str(p.relative_to(ROOT)) for p in sorted((ROOT / "docs").rglob("*.md"))))
BARE_RUN = re.compile(r"(?<![\w-])-m\s+(?:shared|services|sim|experiments)(?![\w/-])"
                      r"|[\"']-m[\"']\s*,\s*[\"'](?:shared|services|sim|experiments)\b")
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _python_files() -> Iterator[Path]:
    for folder in PYTHON_FOLDERS:
        yield from sorted((ROOT / folder).rglob("*.py"))


def bare_uses(source: str, filename: str = "<source>") -> list[str]:
    """Each bare use of the four names in ``source``: an absolute import, a ``"-m", NAME`` pair in a list or
    tuple, a NAME passed to a ``*spawn*`` helper (the test helpers that run ``python -m NAME``), or a string
    that is a module of the checkout by its bare dotted name (importlib, mock targets, logger names)."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Constant) and _bare_module_path(node.value):
            found.append(f"{node.lineno}: {node.value!r}")
        if isinstance(node, ast.Import):
            found += [f"{node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] in BARE]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _bare(node.module):
            found.append(f"{node.lineno}: from {node.module} import ...")
        elif isinstance(node, ast.List | ast.Tuple):
            pairs = zip(node.elts, node.elts[1:], strict=False)
            found += [f"{b.lineno}: -m {b.value}" for a, b in pairs if _const(a) == "-m" and _bare(_const(b))]
        elif isinstance(node, ast.Call) and "spawn" in _called(node):
            found += [f"{a.lineno}: {_called(node)}({a.value!r})" for a in node.args if _bare(_const(a))]
    return found


def _const(node: ast.AST) -> object:
    return node.value if isinstance(node, ast.Constant) else None


def _bare(value: object) -> bool:
    return isinstance(value, str) and value.split(".")[0] in BARE


def _bare_module_path(value: object) -> bool:
    """``value`` is a bare package name, then a module or package of that folder (like shared/keys.py)."""
    if not isinstance(value, str) or not re.fullmatch(r"[a-z_]+(?:\.[A-Za-z_]\w*)+", value):
        return False
    top, first = value.split(".")[:2]
    return top in BARE and ((ROOT / top / f"{first}.py").is_file() or (ROOT / top / first).is_dir())


def _called(node: ast.Call) -> str:
    func = node.func
    return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""


def test_no_module_uses_the_bare_package_names() -> None:
    found = [f"{path.relative_to(ROOT)}:{use}" for path in _python_files()
             for use in bare_uses(path.read_text(), str(path))]
    assert not found, "import or run these as edgetrace.<name>:\n" + "\n".join(found)


@pytest.mark.parametrize(("source", "use"), [
    ("import {0}.keys\n", "import {0}.keys"),
    ("import numpy, {0} as s\n", "import {0}"),
    ("def f():\n    from {0}.bus import Bus\n", "from {0}.bus import ..."),
    ("cmd = [sys.executable, '-m', '{0}']\n", "-m {0}"),
    ("router.spawn('{0}', wait_for='sim')\n", "spawn('{0}')"),
    ("patch('{0}.' + 'x')\n", None),
])
def test_the_check_sees_each_kind_of_bare_use(source: str, use: str | None) -> None:
    for name in BARE:
        if use is None:  # a module path string; pieces joined so that the rewrite leaves the example alone
            first = next(p.stem for p in sorted((ROOT / name).glob("*.py")) if p.stem != "__init__")
            assert bare_uses(f"patch({name + '.' + first!r})\n"), name
            assert not bare_uses(f"patch({name + '.no_such_module'!r})\n"), name
            continue
        assert any(use.format(name) in u for u in bare_uses(source.format(name))), (source, name)
    fine = source.format("edgetrace.shared").replace("as s", "as t")
    assert bare_uses(fine) == []
    assert bare_uses("from .keys import x\nrouter.spawn('x', wait_for='sim')\n") == []


def test_commands_and_launcher_tables_run_edgetrace_modules() -> None:
    bad = [f"{name}:{n}: {line.strip()}" for name in COMMAND_FILES if (ROOT / name).is_file()
           for n, line in enumerate((ROOT / name).read_text().splitlines(), start=1) if BARE_RUN.search(line)]
    assert not bad, "run these as python -m edgetrace.<name>:\n" + "\n".join(bad)
    modules = [m for m, _ in cli.COMMANDS.values()] + list(bench.SECTIONS.values())
    for service in compose.load(compose.DEFAULT_FILE, env={}).services.values():
        if "-m" in service.command:
            modules.append(service.command[service.command.index("-m") + 1])
    assert all(m.startswith("edgetrace.") and importlib.util.find_spec(m) for m in modules), modules
    # (pieces joined, so that the rewrite to edgetrace.* leaves these examples alone)
    assert BARE_RUN.search("python -m " + "sim") and BARE_RUN.search('["python", "-m", ' + '"services.nope"]')
    assert not BARE_RUN.search("python -m edgetrace.sim; see services/pins and sim-taps.png")


# --- the wheel, built offline and installed with --target --------------------------------------------------

def _can_build_offline() -> str | None:
    """Why this interpreter cannot build a wheel without a network, or None if it can."""
    import setuptools

    if tuple(int(p) for p in setuptools.__version__.split(".")[:2]) >= (70, 1):
        return None  # setuptools has bdist_wheel itself
    if importlib.util.find_spec("wheel") is None:
        return f"setuptools {setuptools.__version__} needs the 'wheel' package (the dev extra; make install)"
    return None


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel, built with this interpreter's setuptools from a copy of what the repository ships."""
    if why := _can_build_offline():
        pytest.skip(why)
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("edgetrace", *BARE, "deploy"):
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=ignore)
    for name in ("pyproject.toml", "README.md", "compose.yaml"):
        shutil.copy(ROOT / name, src / name)
    out = base / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "--no-index",
           "-w", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = out.glob("edgetrace-*.whl")
    return wheel


def test_the_wheel_holds_only_edgetrace_with_every_module_and_data_file(built: Path) -> None:
    names = set(zipfile.ZipFile(built).namelist())
    assert {n.split("/")[0] for n in names} == {"edgetrace", f"edgetrace-{edgetrace.__version__}.dist-info"}
    shipped = {f"edgetrace/{p.relative_to(ROOT)}" for folder in BARE for p in (ROOT / folder).rglob("*")
               if p.suffix in (".py", ".json", ".yaml") and "__pycache__" not in p.parts}
    missing = sorted(shipped - names)
    assert not missing, f"not in the wheel (list the package in pyproject.toml's packages): {missing}"
    with zipfile.ZipFile(built) as wheel:
        for inside, repo in (("compose.yaml", "compose.yaml"), ("deploy/zenoh/router.json5",
                                                                "deploy/zenoh/router.json5")):
            assert wheel.read(f"edgetrace/{inside}") == (ROOT / repo).read_bytes(), inside
        entry = wheel.read(f"edgetrace-{edgetrace.__version__}.dist-info/entry_points.txt").decode()
    assert "edgetrace = edgetrace.services.cli:main" in entry


@dataclasses.dataclass(frozen=True)
class Installed:
    """The wheel installed with --target, run by a fresh venv's Python outside the checkout."""

    python: Path
    target: Path
    env: dict[str, str]
    cwd: Path

    def run(self, *cmd: str) -> subprocess.CompletedProcess[str]:
        """``edgetrace ...`` (the installed script) or ``python ...``, from ``cwd``."""
        program = str(self.target / "bin" / "edgetrace") if cmd[0] == "edgetrace" else str(self.python)
        return subprocess.run([program, *cmd[1:]], env=self.env, cwd=self.cwd, capture_output=True, text=True,
                              timeout=120)


@pytest.fixture(scope="module")
def installed(built: Path, tmp_path_factory: pytest.TempPathFactory) -> Installed:
    """The fresh venv reaches this interpreter's dependencies through a plain .pth path, so no .pth of
    theirs runs: an editable install's finder (which maps a checkout, bare names included) is not loaded."""
    base = tmp_path_factory.mktemp("installed")
    venv.create(base / "venv", with_pip=False, symlinks=True)
    python = base / "venv" / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]
    (Path(purelib) / "edgetrace-test-deps.pth").write_text("".join(f"{d}\n" for d in deps))
    target = base / "target"
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--target", str(target),
                    str(built)], capture_output=True, text=True, check=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(ONE_THREAD, PYTHONPATH=str(target), EDGETRACE_HOME=str(base / "home"), PYTHONUNBUFFERED="1")
    (base / "elsewhere").mkdir()
    return Installed(python, target, env, base / "elsewhere")


def test_the_install_has_no_bare_names_and_imports_from_its_target(installed: Installed) -> None:
    target = installed.target
    top = sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info"))
    assert top == ["bin", "edgetrace"], top
    probe = ("import importlib.util, edgetrace.shared.keys as k, edgetrace.sim.rig as r; "
             "print([importlib.util.find_spec(n) for n in ('shared', 'services', 'sim', 'experiments')]); "
             "print(k.__file__); print(r.__file__)")
    done = installed.run("python", "-c", probe)
    assert done.returncode == 0, done.stderr
    specs, keys_file, rig_file = done.stdout.splitlines()
    assert specs == "[None, None, None, None]"
    assert Path(keys_file).is_relative_to(target) and Path(rig_file).is_relative_to(target), done.stdout
    version = installed.run("edgetrace", "--version")
    assert version.stdout.strip() == f"edgetrace {edgetrace.__version__}", version.stderr


@pytest.mark.integration
def test_edgetrace_up_and_down_run_a_stack_from_the_install(installed: Installed) -> None:
    port, home = free_port(), Path(installed.env["EDGETRACE_HOME"])
    up = subprocess.Popen([str(installed.target / "bin" / "edgetrace"), "up", "--profile", "sim", "--port",
                           str(port)], env=installed.env, cwd=installed.cwd, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    try:
        assert up.stdout is not None
        out = ""
        for line in up.stdout:
            out += line
            if line.startswith("ready"):
                break
        assert "ready" in out, out + up.communicate(timeout=30)[1]
        state = json.loads((home / "stacks" / f"{port}.json").read_text())
        names = {p["name"] for p in state["processes"]}
        assert {"router", "model", "pins", "coordinator", "sim"} <= names, names
        for proc in state["processes"]:  # the installed copy, from where it is imported (or a working_dir
            pid = proc["pid"]  # in the launcher's volumes, the coordinator's); never beside the bare folders
            cwd = Path(f"/proc/{pid}/cwd").resolve()
            assert cwd == installed.target.resolve() or cwd.is_relative_to(home.resolve()), (proc, cwd)
            assert Path(os.readlink(f"/proc/{pid}/exe")) == installed.python.resolve(), proc
        models = installed.run("edgetrace", "model", "list", "--connect", f"tcp/127.0.0.1:{port}")
        assert models.returncode == 0, models.stderr
        down = installed.run("edgetrace", "down", "--port", str(port))
        assert down.returncode == 0, down.stdout + down.stderr
        assert up.wait(timeout=60) == 0, up.communicate()[1]
        assert not (home / "stacks" / f"{port}.json").exists()
    finally:
        if up.poll() is None:
            up.terminate()
            up.communicate(timeout=30)
