"""``edgetrace up --secure``: the real compose services behind the shipped secure router config, each
logged in as its identity. A run goes through every allowed path (arm, pins, model writes, progress);
the tool identity watches it but cannot start one."""

from __future__ import annotations

from pathlib import Path

import pytest

from edgetrace.services.launcher.compose import DEFAULT_FILE
from edgetrace.services.launcher.secure import identity_config, init
from edgetrace.services.launcher.stack import LocalStack
from edgetrace.services.model.client import ModelClient
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus, BusConfig
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import NoResponder
from edgetrace.shared.rig_messages import Empty

pytestmark = pytest.mark.integration


def test_the_sim_stack_runs_secured_and_the_tool_only_watches(tmp_path: Path) -> None:
    secure = tmp_path / "secure"
    init(secure)
    env = {"EDGETRACE_COORDINATOR_OUT_ROOT": str(tmp_path / "runs")}
    with LocalStack("sim", DEFAULT_FILE, tmp_path / "logs", env, data_dir=tmp_path / "data",
                    timeout_s=180, secure_dir=secure) as stack:
        assert stack.endpoint.startswith("tls/127.0.0.1:")
        alive = {s.name for s in stack.statuses() if s.key}
        assert alive == {"router", "model", "pins", "sim", "coordinator"}
        coordinator = BusConfig(connect=(stack.endpoint,), config=identity_config(secure, "coordinator"))
        with Bus(stack.bus_config) as tool, Bus(coordinator) as driver:
            progress: list[RunProgress] = []
            tool.subscribe(keys.coordinator("sim", "progress"), RunProgress, lambda _k, m: progress.append(m))
            request = RunRequest(stimulus="circle", seed=3,
                                 settings={"step_mm": 10.0, "taps_per_line": 6, "max_steps": 3})
            with pytest.raises(NoResponder):
                tool.request(keys.coordinator("sim", "run"), request, RunReply, timeout_s=5.0)
            reply = driver.request(keys.coordinator("sim", "run"), request, RunReply, timeout_s=300.0)
            assert reply.steps == 3 and reply.taps_total > 0, reply.reason
            status = tool.request(keys.coordinator("sim", "status"), Empty(), RunStatus)
            assert not status.running and status.last_reason == reply.reason
            assert progress and progress[-1].done
            assert "sim-circle" in {m.name for m in ModelClient.list(tool).models}  # one model per stimulus
