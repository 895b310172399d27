"""The coordinator service: lets any tool on the bus start a run on this rig and watch it.

Queryables ``coordinator/run`` (RunRequest → RunReply, one run at a time; a second is refused with
Conflict; only an explicit request sent to its exact key starts one, up to the sim's stimulus size) and
``coordinator/status``; a RunProgress is published on ``coordinator/progress`` after each step.
The record of every run is written under ``out_root/<run id>`` (or the request's relative ``out_dir``,
confined to ``out_root``) on the service's host, and returned in the reply when the request asks
(``return_files``): that is how ``edgetrace run`` fetches it, whichever host the service runs on.
Everything a request can get wrong (settings, the output folder, an existing model) is refused before
the first tap. Policy settings: ``EDGETRACE_POLICY_*`` of the service's environment over the preset, the
request's ``settings`` over those.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgetrace.services.coordinator.checks import confined, policy_env
from edgetrace.services.coordinator.driver import Progress
from edgetrace.services.coordinator.presets import Policy, preset
from edgetrace.services.coordinator.runner import Holder, RunSpec, execute, record_files, run_id
from edgetrace.shared import keys
from edgetrace.shared.bus import Bus
from edgetrace.shared.config import from_env, rig_name
from edgetrace.shared.coordinator_messages import RunProgress, RunReply, RunRequest, RunStatus
from edgetrace.shared.errors import Conflict, EdgetraceError
from edgetrace.shared.lease import holder_name
from edgetrace.shared.rig_messages import Empty
from edgetrace.shared.service import token_key
from edgetrace.shared.sim_messages import SET_STIMULUS_MAX_BYTES

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CoordinatorSettings:
    """Service settings (env ``EDGETRACE_COORDINATOR_*``; ``out_root`` defaults to EDGETRACE_RESULTS_DIR,
    which compose.yaml sets to the results volume). ``model``: the model a request naming none trains
    (empty: one per rig and stimulus, ``sim-circle``)."""

    out_root: str = "results/runs"
    model: str = ""

    def __post_init__(self) -> None:
        if self.model:
            keys.check_name(self.model, "EDGETRACE_COORDINATOR_MODEL")


class Coordinator:
    """State of the service: at most one run at a time."""

    def __init__(self, bus: Bus, rig: str, settings: CoordinatorSettings,
                 policy_defaults: Mapping[str, Any] | None = None) -> None:
        self.bus, self.rig, self.settings = bus, rig, settings
        self.root = Path(settings.out_root).resolve()
        self.policy_defaults = dict(policy_defaults or {})
        self.holder = Holder(holder_name("coordinator"), token_key("coordinator"))
        self._lock = threading.Lock()
        self._status = RunStatus(running=False)
        self._publish = bus.publisher(keys.coordinator(rig, "progress"))

    def run(self, req: RunRequest) -> RunReply:
        if not self._lock.acquire(blocking=False):
            raise Conflict(f"a run is already going on rig {self.rig} ({self._status.run_id})")
        ident = run_id()
        try:
            spec = self._spec(req)
            out = confined(self.root, req.out_dir or ident)
            self._status = RunStatus(running=True, run_id=ident)
            outcome = execute(self.bus, spec, out, self.holder, on_progress=self._on_progress(ident),
                              run_id=ident)
            m = outcome.metrics
            self._status = RunStatus(running=False, run_id=ident, step=m.steps, taps=m.taps_total,
                                     last_reason=m.reason)
            files = record_files(out) if req.return_files else {}
            return RunReply(run_id=ident, completed=m.completed, reason=m.reason, steps=m.steps,
                            taps_total=m.taps_total, taps_in_model=m.taps_in_model, lines_added=m.lines_added,
                            wall_s=m.wall_s, mean_error_mm=m.mean_error_mm, sd_error_mm=m.sd_error_mm,
                            record_dir=str(out), model=spec.model_name(), tracked=m.tracked, files=files)
        except EdgetraceError as exc:
            self._status = RunStatus(running=False, run_id=ident, step=self._status.step,
                                     taps=self._status.taps, last_reason=f"failed: {exc.message}")
            raise
        finally:
            if self._status.running:
                self._status = RunStatus(running=False, run_id=self._status.run_id, last_reason="failed")
            self._lock.release()

    def status(self, _req: Empty) -> RunStatus:
        return self._status

    def _spec(self, req: RunRequest) -> RunSpec:
        values = {**preset(req.preset).as_dict(), **self.policy_defaults, **req.settings}
        policy = Policy.from_dict(values)
        model = req.model or self.settings.model
        return RunSpec(policy=policy, stimulus=req.stimulus, stimulus_json=req.stimulus_json,
                       seed=req.seed, rig=self.rig, model=model, fresh=req.fresh)

    def _on_progress(self, ident: str) -> Callable[[Progress], None]:
        def publish(p: Progress) -> None:
            x, y = p.edge if p.edge is not None else (None, None)
            self._status = RunStatus(running=not p.done, run_id=ident, step=p.step, taps=p.taps)
            self._publish(RunProgress(run_id=ident, step=p.step, taps=p.taps, lines_added=p.lines_added,
                                      phase=p.phase, x_mm=x, y_mm=y, done=p.done, reason=p.reason))

        return publish


def setup(bus: Bus) -> None:
    """Declare the coordinator's queryables on this process's rig; bad settings stop the service now."""
    rig = rig_name()
    results = os.environ.get("EDGETRACE_RESULTS_DIR")
    explicit = "EDGETRACE_COORDINATOR_OUT_ROOT" in os.environ
    defaults = {"out_root": results} if results and not explicit else {}
    settings = from_env(CoordinatorSettings, "EDGETRACE_COORDINATOR_", None, **defaults)
    coordinator = Coordinator(bus, rig, settings, policy_env())
    bus.serve(keys.coordinator(rig, "run"), RunRequest, coordinator.run, side_effect=True,
              max_bytes=SET_STIMULUS_MAX_BYTES)
    bus.serve(keys.coordinator(rig, "status"), Empty, coordinator.status)
    log.info("coordinator serving %s (records under %s)", keys.coordinator(rig, "run"), coordinator.root)
