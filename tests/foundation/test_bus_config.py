"""BusConfig and a zenoh config file (EDGETRACE_ZENOH_CONFIG): passed whole, overridden by the settings
given, relative paths read from the file's folder, errors naming the file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import ConfigError


def _get(config: BusConfig, key: str) -> object:
    return json.loads(config.zenoh_config().get_json(key))


def _file(tmp_path: Path, text: str, name: str = "zenoh.json5") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_without_a_file_a_client_of_the_local_router() -> None:
    config = BusConfig()
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(BusConfig(mode="peer"), "listen/endpoints") == [], "zenoh's peer default is every interface"


def test_the_file_is_passed_whole_and_settings_given_override_it(tmp_path: Path) -> None:
    path = _file(tmp_path, """// a comment, as JSON5 allows
    { mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] },
      queries_default_timeout: 1234,
      transport: { link: { tls: { root_ca_certificate: "certs/ca.pem",
                                  listen_certificate: "/abs/router.pem" } },
                   auth: { usrpwd: { user: "tool", password: "pw", dictionary_file: "pw.txt" } } } }""")
    from_file = BusConfig(config=path)
    assert _get(from_file, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert _get(from_file, "queries_default_timeout") == 1234
    assert _get(from_file, "transport/auth/usrpwd/user") == "tool"
    assert _get(from_file, "transport/link/tls/root_ca_certificate") == str(tmp_path / "certs" / "ca.pem")
    assert _get(from_file, "transport/link/tls/listen_certificate") == "/abs/router.pem"
    assert _get(from_file, "transport/auth/usrpwd/dictionary_file") == str(tmp_path / "pw.txt")
    overridden = BusConfig(config=path, connect=("tls/127.0.0.1:9",), mode="peer",
                           listen=("tcp/127.0.0.1:8",))
    assert _get(overridden, "connect/endpoints") == ["tls/127.0.0.1:9"]
    assert _get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:8"]
    assert _get(overridden, "mode") == "peer"


def test_the_environment_names_the_file(tmp_path: Path) -> None:
    path = _file(tmp_path, '{ mode: "client", connect: { endpoints: ["tcp/10.0.0.2:7447"] } }')
    config = BusConfig.from_env(env={"EDGETRACE_ZENOH_CONFIG": str(path), "EDGETRACE_ZENOH_MODE": "client"})
    assert config.config == path and config.mode == "client"
    assert _get(config, "connect/endpoints") == ["tcp/10.0.0.2:7447"]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('{ mode: "client",, }', "expected identifier"),
        ('{ mode: "banana" }', "unknown variant `banana`"),
        ('{ mode: "client", connect: { endpoints: ["tcp/1.2.3.4:1"] }, bogus: 1 }', "unknown field `bogus`"),
        ('{ mode: "client" }', "names no router"),
    ],
)
def test_a_bad_file_is_reported_with_its_path_and_zenohs_message(
    tmp_path: Path, text: str, words: str
) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        Bus(BusConfig(config=path))
    assert str(path) in str(info.value) and words in str(info.value)
    assert "/root/.cargo" not in str(info.value), "zenoh's source location is noise"


def test_a_missing_file_is_reported(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.json5 is not a file"):
        BusConfig(config=tmp_path / "missing.json5").zenoh_config()


def test_a_bad_mode_in_the_environment_names_the_variable() -> None:
    with pytest.raises(ConfigError, match="EDGETRACE_ZENOH_MODE must be one of client, peer, router"):
        BusConfig.from_env(env={"EDGETRACE_ZENOH_MODE": "server"})


def test_the_router_refuses_a_bad_config_file_naming_it(tmp_path: Path) -> None:
    path = _file(tmp_path, '{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:1"] }, bogus: 1 }')
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-m", "edgetrace.shared.router", "--config", str(path)], cwd=root,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "router cannot start" in proc.stderr and str(path) in proc.stderr and "bogus" in proc.stderr
