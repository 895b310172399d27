"""The CLI refuses bad input before any work, in one line and in its own words (flags, variables), and
reports a router that does not answer with the endpoint and what to try. Nothing here reaches a stack,
except the dead-router checks, which ask a free loopback port."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import edgetrace
from edgetrace.services import cli
from edgetrace.shared.router import free_port


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``edgetrace argv``: it must exit with 2 and say one line on stderr, without a traceback."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    said = capsys.readouterr()
    assert code == 2, said
    lines = said.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in said.err, said.err
    return lines[0]


@pytest.mark.parametrize(("argv", "words"), [
    (["run", "--seed", "-1"], "edgetrace run: --seed must be >= 0; got -1"),
    (["run", "--seed", "x"],
     "edgetrace run: argument --seed: invalid int value: 'x'; see 'edgetrace run --help'"),
    (["run", "--step", "-1"], "edgetrace run: --step must be a positive finite number; got -1.0"),
    (["run", "--taps-per-line", "2"], "edgetrace run: --taps-per-line must be at least 3; got 2"),
    (["run", "--max-steps", "0"], "--max-steps"),
    (["run", "--model", "a/b"], "edgetrace run: --model must be 1-64 characters"),
    (["run", "--rig", "a*"], "edgetrace run: --rig must be 1-64 characters"),
    (["run", "--stimulus", "square"], "argument --stimulus: invalid choice: 'square'"),
    (["run", "--stimulus", "circle", "--stimulus-file", "x.json"], "not allowed with argument"),
    (["run", "--local", "--connect", "tcp/127.0.0.1:1"], "not allowed with argument"),
    (["run", "--connect", "nowhere"],
     "edgetrace run: --connect: zenoh endpoints look like tcp/127.0.0.1:7447"),
    (["nonsense"], "edgetrace: argument COMMAND: invalid choice: 'nonsense'"),
])
def test_bad_flags_are_one_line_naming_the_flag(argv: list[str], words: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    line = _fails(argv, capsys)
    assert words in line, line
    assert "step_mm" not in line and "taps_per_line" not in line and "max_steps" not in line


def test_an_output_that_is_a_file_or_below_one_is_refused_before_any_stack(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "results"
    a_file.write_text("not a folder")
    line = _fails(["run", "--stimulus", "circle", "--out", str(a_file), "--connect", "tcp/127.0.0.1:1"],
                  capsys)
    assert line == f"edgetrace run: --out: {a_file} exists and is not a folder"
    line = _fails(["run", "--out", str(a_file / "run"), "--connect", "tcp/127.0.0.1:1"], capsys)
    assert f"cannot create {a_file / 'run'}: {a_file} is not a folder" in line
    assert a_file.read_text() == "not a folder"


def test_an_unreadable_stimulus_file_names_the_flag(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    line = _fails(["run", "--stimulus-file", str(tmp_path / "missing.json")], capsys)
    assert line.startswith(f"edgetrace run: --stimulus-file: cannot read {tmp_path / 'missing.json'}")


def test_policy_variables_are_honoured_checked_and_flags_win(monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from edgetrace.services.coordinator.cli_run import request_from_args

    monkeypatch.setenv("EDGETRACE_POLICY_STEP_MM", "abc")
    line = _fails(["run"], capsys)
    assert line == "edgetrace run: EDGETRACE_POLICY_STEP_MM must be a float; got 'abc' instead"
    monkeypatch.setenv("EDGETRACE_POLICY_STEP_MM", "-2")
    assert "EDGETRACE_POLICY_STEP_MM must be a positive" in _fails(["run"], capsys)
    monkeypatch.setenv("EDGETRACE_POLICY_STEP_MM", "7")
    monkeypatch.setenv("EDGETRACE_POLICY_MAX_STEPS", "9")
    parser = _run_parser()
    assert request_from_args(parser.parse_args([])).settings == {"step_mm": 7.0, "max_steps": 9}
    assert request_from_args(parser.parse_args(["--step", "3"])).settings == {"step_mm": 3.0, "max_steps": 9}


def _run_parser() -> cli.OneLineParser:
    from edgetrace.services.coordinator import cli_run

    parser = cli.OneLineParser(prog="edgetrace run")
    cli_run.add_arguments(parser)
    return parser


@pytest.mark.parametrize("command", [["run", "--stimulus", "circle"], ["model", "list"],
                                     ["model", "info", "sim-circle"]])
def test_a_dead_router_is_named_with_what_to_try(command: list[str], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    line = _fails([*command, "--connect", endpoint], capsys)
    prefix = "edgetrace run" if command[0] == "run" else f"edgetrace model {command[1]}"
    assert line.startswith(f"{prefix}: no zenoh router answers at {endpoint} (--connect) within 1.5 s")
    assert "make up" in line and "BusConfig" not in line and "/root/.cargo" not in line


def test_the_same_from_the_environment(monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv("EDGETRACE_ZENOH_CONNECT", endpoint)
    line = _fails(["model", "list"], capsys)
    assert f"no zenoh router answers at {endpoint} (EDGETRACE_ZENOH_CONNECT)" in line


@pytest.mark.parametrize(("content", "why"), [
    ('{"taxels": [1, 2]}', "must hold a JSON array of numbers"),
    ('[1, "x"]', "must hold a JSON array of numbers"),
    ("not json", "must hold a JSON array of numbers"),
    ("3.5", "must hold one tap (D values) or k taps (k x D); got shape ()"),
    ("[[[1.0]]]", "got shape (1, 1, 1)"),
    ("[]", "got shape (0,)"),
])
def test_model_predict_refuses_a_file_that_is_not_taxels_before_connecting(
        content: str, why: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tap.json"
    path.write_text(content)
    line = _fails(["model", "predict", "m", str(path), "--connect", "tcp/127.0.0.1:1"], capsys)
    assert line.startswith(f"edgetrace model predict: {path} ") and why in line, line


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"edgetrace {edgetrace.__version__}", out
    assert json.dumps(out)  # one printable line
