"""The shipped secure bus for real: deploy/zenoh/router.json5 on the project's Python router, TLS with a CA
made now by ``edgetrace secure init``, user/password identities, and the real model server and sim serving
behind it. A "tool" may read and predict but not write models or drive the arm; strangers get nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from cryptography import x509

from edgetrace.services.launcher.secure import IDENTITIES, identity_config, init
from edgetrace.services.model.client import ModelClient
from edgetrace.services.model.synthetic import EdgeSensor
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.errors import BusError, NoResponder, RequestTimeout
from edgetrace.shared.messages import Array, encode
from edgetrace.shared.model_messages import PredictRequest
from edgetrace.shared.process import stop
from edgetrace.shared.rig_messages import Empty, Pose, PoseReply, StopRequest, TapReply, TapRequest
from edgetrace.shared.router import free_port

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
RIG = "acltest"
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class SecureBus:
    """A router with the shipped secure configuration and the services started behind it."""

    folder: Path
    endpoint: str
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def config(self, identity: str, timeout_s: float = 10.0) -> BusConfig:
        return BusConfig(connect=(self.endpoint,), config=identity_config(self.folder, identity),
                         connect_timeout_s=timeout_s)

    def spawn(self, identity: str, module: str, **env: str) -> None:
        full = {**ONE_THREAD, "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1",
                "EDGETRACE_ZENOH_CONNECT": self.endpoint,
                "EDGETRACE_ZENOH_CONFIG": str(identity_config(self.folder, identity)), **env}
        self.processes.append(subprocess.Popen([sys.executable, "-m", module], cwd=ROOT, env=full))


def _stop(proc: subprocess.Popen[bytes]) -> None:
    stop(proc, timeout_s=10.0)


def _wait_alive(bus: Bus, stack: SecureBus, services: list[str], timeout_s: float = 120.0) -> None:
    """Wait for the services' tokens, failing at once if one of the processes exits."""
    deadline = time.monotonic() + timeout_s
    while True:
        dead = [p.args for p in stack.processes if p.poll() is not None]
        assert not dead, f"exited while starting: {dead}"
        try:
            bus.wait_alive(services, timeout_s=1.0)
            return
        except RequestTimeout:
            assert time.monotonic() < deadline, f"not alive after {timeout_s} s: {services}"


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureBus]:
    folder = tmp_path_factory.mktemp("secure")
    init(folder)
    stack = SecureBus(folder, f"tls/127.0.0.1:{free_port()}")
    router = [sys.executable, "-m", "edgetrace.shared.router",
              "--config", str(folder / "router" / "router.json5"),
              "--listen", stack.endpoint]
    stack.processes.append(subprocess.Popen(router, cwd=ROOT))
    try:
        stack.spawn("model", "edgetrace.services.model", EDGETRACE_MODEL_STORE_DIR=str(folder / "models"))
        stack.spawn("rig", "edgetrace.sim", EDGETRACE_RIG=RIG, EDGETRACE_SIM_STIMULUS="circle",
                    EDGETRACE_SIM_FRAMES_PER_TAP="5")
        with Bus(stack.config("tool", timeout_s=30.0)) as bus:
            _wait_alive(bus, stack, ["router", "model", "sim"])
        yield stack
    finally:
        for proc in reversed(stack.processes):
            _stop(proc)


@pytest.fixture(scope="module")
def taught(secure: SecureBus) -> tuple[np.ndarray, int]:
    """The coordinator teaches model 'acl' a reference and two lines; returns a probe tap and the revision."""
    sensor = EdgeSensor(noise_px=1.0, seed=7)
    positions = np.linspace(-10.0, 10.0, 21)
    with Bus(secure.config("coordinator")) as bus:
        model = ModelClient(bus, "acl")
        model.set_reference(sensor.tap(0.0))
        for edge, angle in ((1.3, 0.0), (-2.1, 0.35)):
            assert model.add_line(sensor.line(positions, edge, angle), positions).added
        return sensor.tap(2.0), model.info().revision


def test_the_tool_identity_predicts_but_cannot_reset_or_write_a_model(
    secure: SecureBus, taught: tuple[np.ndarray, int]
) -> None:
    probe, revision = taught
    with Bus(secure.config("tool")) as bus:
        tool = ModelClient(bus, "acl")
        before = tool.predict(probe)
        assert before.revision == revision and abs(before.r_mm - 2.0) < 2.0
        assert tool.info().revision == revision
        assert [m.name for m in ModelClient.list(bus).models] == ["acl"]
        assert tool.export()
        with pytest.raises(NoResponder):
            tool.reset()
        with pytest.raises(NoResponder):
            tool.set_reference(probe)
        with pytest.raises(NoResponder):
            tool.import_(tool.export(), replace=True)
        assert tool.predict(probe) == before, "the denied writes changed nothing"
    with Bus(secure.config("coordinator")) as bus:
        assert ModelClient(bus, "acl").info().revision == revision


def test_the_tool_identity_cannot_tap_stop_or_move_the_arm(secure: SecureBus) -> None:
    tap = TapRequest(pose=Pose(x_mm=30.0, y_mm=0.0))
    with Bus(secure.config("coordinator")) as coordinator, Bus(secure.config("tool")) as tool:
        first = coordinator.request(keys.arm(RIG, "tap"), tap, TapReply, timeout_s=30.0)
        with pytest.raises(NoResponder):
            tool.request(keys.arm(RIG, "tap"), tap, TapReply, timeout_s=5.0)
        with pytest.raises(NoResponder):
            tool.request(keys.arm(RIG, "stop"), StopRequest(reason="not yours"), PoseReply)
        second = coordinator.request(keys.arm(RIG, "tap"), tap, TapReply, timeout_s=30.0)
        assert second.tap_id == first.tap_id + 1, "no tap happened between the coordinator's two"
        assert not coordinator.request(keys.arm(RIG, "pose"), Empty(), PoseReply).stopped


def test_a_wildcard_query_from_any_identity_reaches_no_service(secure: SecureBus, taught: object) -> None:
    for identity in ("tool", "coordinator"):
        with Bus(secure.config(identity)) as bus:
            assert list(bus.session.get("edgetrace/@v1/**", timeout=5.0)) == []


def test_the_tool_identity_cannot_impersonate_a_service(
    secure: SecureBus, taught: tuple[np.ndarray, int]
) -> None:
    """A queryable or a liveliness token the tool declares on the model's keys never reaches anyone."""
    probe, _ = taught
    with Bus(secure.config("tool")) as tool:
        tool.session.declare_queryable(keys.model("*", "predict"), lambda q: q.reply(q.key_expr, b"forged"))
        tool.session.liveliness().declare_token(keys.alive("model", "forged"))
        with Bus(secure.config("coordinator")) as coordinator:
            ModelClient(coordinator, "acl").predict(probe)  # the real server answers
            payload = encode(PredictRequest(taxels=Array.of(probe)))
            key = keys.model("acl", "predict")
            replies = list(coordinator.session.get(key, payload=payload, timeout=5.0))
            assert len(replies) == 1 and replies[0].ok is not None
            assert replies[0].ok.payload.to_bytes() != b"forged"
            assert "forged" not in {a.instance for a in coordinator.alive()}


def _refused(config: BusConfig) -> str:
    with pytest.raises(BusError) as info, Bus(config):
        pass
    return str(info.value)


def test_a_client_without_credentials_or_with_a_wrong_password_is_refused(secure: SecureBus,
                                                                          tmp_path: Path) -> None:
    ca = secure.folder / "tool" / "ca.pem"
    anonymous = tmp_path / "anonymous.json5"
    tls = {"tls": {"root_ca_certificate": str(ca)}}
    anonymous.write_text(json.dumps({"mode": "client", "transport": {"link": tls}}))
    wrong = tmp_path / "wrong.json5"
    guessed = {"usrpwd": {"user": "coordinator", "password": "guessed"}}
    wrong.write_text(json.dumps({"mode": "client", "transport": {"link": tls, "auth": guessed}}))
    for path in (anonymous, wrong):
        assert "Unable to connect" in _refused(BusConfig(connect=(secure.endpoint,), config=path,
                                                          connect_timeout_s=3.0))
    with Bus(secure.config("tool")) as bus:  # the router was up all along
        assert "model" in {a.service for a in bus.alive()}


def test_a_client_that_does_not_trust_the_ca_or_speaks_plain_tcp_is_refused(secure: SecureBus,
                                                                            tmp_path: Path) -> None:
    elsewhere = init(tmp_path / "other")  # the same identities, signed by another CA
    stranger = BusConfig(connect=(secure.endpoint,), config=elsewhere["tool"], connect_timeout_s=3.0)
    assert "Unable to connect" in _refused(stranger)
    plain = secure.endpoint.replace("tls/", "tcp/")
    assert "Unable to connect" in _refused(BusConfig(connect=(plain,), connect_timeout_s=3.0))


def test_init_writes_private_files_and_refuses_to_overwrite(tmp_path: Path) -> None:
    written = init(tmp_path / "s")
    assert set(written) == {"router", *IDENTITIES}
    secret = [tmp_path / "s" / "router" / "router-key.pem", tmp_path / "s" / "router" / "passwords.txt",
              *(written[i] for i in IDENTITIES)]
    assert all(path.stat().st_mode & 0o077 == 0 for path in secret)
    users = [line.split(":")[0] for line in (tmp_path / "s" / "router" / "passwords.txt").read_text().split()]
    assert users == list(IDENTITIES)
    with pytest.raises(Exception, match="already holds a secure setup"):
        init(tmp_path / "s")
    assert init(tmp_path / "s", force=True)["tool"].read_text() != ""


@pytest.mark.skipif(os.geteuid() != 0, reason="giving files to another uid needs root")
def test_init_gives_the_folder_to_the_containers_user(tmp_path: Path) -> None:
    written = init(tmp_path / "s", owner=10001)
    paths = [tmp_path / "s", *(tmp_path / "s").rglob("*")]
    assert {p.stat().st_uid for p in paths} == {10001}
    assert written["model"].stat().st_mode & 0o777 == 0o600


def test_the_secure_init_command_prints_what_it_wrote_and_refuses_to_overwrite(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "edgetrace.services.cli", "secure", "init", str(tmp_path / "s"),
           "--host", "rig.local"]
    first = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert first.returncode == 0, first.stderr
    assert all(str(tmp_path / "s" / i) in first.stdout for i in IDENTITIES)
    assert "edgetrace up --secure" in first.stdout
    cert = x509.load_pem_x509_certificate((tmp_path / "s" / "router" / "router.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"router", "localhost", "rig.local"} <= set(names.get_values_for_type(x509.DNSName))
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert again.returncode == 1 and "already holds a secure setup" in again.stderr
