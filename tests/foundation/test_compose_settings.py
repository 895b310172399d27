"""Every EDGETRACE_<SERVICE>_* variable compose.yaml sets is a setting that service reads: a misspelt
variable is otherwise ignored in silence (the model store once was)."""

from __future__ import annotations

from pathlib import Path

import pytest

from edgetrace.services.arm.settings import ArmSettings
from edgetrace.services.coordinator.service import CoordinatorSettings
from edgetrace.services.coordinator.settings import PolicySettings
from edgetrace.services.launcher import compose
from edgetrace.services.launcher.compose import DEFAULT_FILE
from edgetrace.services.model.settings import ModelSettings
from edgetrace.services.observe.__main__ import ViewSettings
from edgetrace.services.pins.settings import PinsSettings
from edgetrace.shared.bus import BusConfig
from edgetrace.shared.config import setting_names
from edgetrace.sim.rig import SimSettings

PREFIXES: dict[str, set[str]] = {
    "EDGETRACE_ZENOH_": setting_names(BusConfig),
    "EDGETRACE_MODEL_": setting_names(ModelSettings),
    "EDGETRACE_PINS_": setting_names(PinsSettings),
    "EDGETRACE_ARM_": setting_names(ArmSettings),
    "EDGETRACE_SIM_": setting_names(SimSettings),
    "EDGETRACE_COORDINATOR_": setting_names(CoordinatorSettings),
    "EDGETRACE_POLICY_": setting_names(PolicySettings),
    "EDGETRACE_VIEW_": setting_names(ViewSettings),
}
GLOBAL = {"EDGETRACE_RIG", "EDGETRACE_LOG_LEVEL", "EDGETRACE_RESULTS_DIR", "EDGETRACE_INSTANCE"}


def unknown(variables: list[str]) -> list[str]:
    bad = []
    for var in variables:
        if var in GLOBAL or not var.startswith("EDGETRACE_"):
            continue
        prefix = next((p for p in PREFIXES if var.startswith(p)), None)
        if prefix is None or var[len(prefix):].lower() not in PREFIXES[prefix]:
            bad.append(var)
    return bad


@pytest.mark.parametrize("path", [DEFAULT_FILE, Path(__file__).resolve().parents[2] / "compose.secure.yaml"])
def test_every_edgetrace_variable_in_compose_is_a_setting(path: Path) -> None:
    doc = compose.read(path, env={})
    for name, spec in doc["services"].items():
        assert unknown(sorted(compose.environment(spec))) == [], f"{path.name}: service {name}"


@pytest.mark.parametrize("var", ["EDGETRACE_MODEL_STORE", "EDGETRACE_PINS_SORCE", "EDGETRACE_FOO"])
def test_a_misspelt_variable_is_caught(var: str) -> None:
    assert unknown([var]) == [var]


def test_nested_settings_are_expanded() -> None:
    assert {"source", "min_pins", "keep_taps"} <= setting_names(PinsSettings)
