"""Fixtures of the arm tests: a fake controller on loopback and settings fast enough for tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from edgetrace.services.arm.settings import ArmSettings

from .fake_controller import FakeController

# high speeds (limits raised to match) so a tap takes milliseconds against the fake
FAST = {
    "move_speed_mm_s": 2000.0, "tap_speed_mm_s": 1000.0, "angular_speed_deg_s": 3600.0,
    "max_linear_speed_mm_s": 2000.0, "max_angular_speed_deg_s": 3600.0,
    "connect_timeout_s": 2.0, "reply_timeout_s": 2.0, "reconnect_timeout_s": 5.0,
}


def fast_env(port: int) -> dict[str, str]:
    """The same settings as environment variables, for a spawned bridge."""
    env = {f"EDGETRACE_ARM_{k.upper()}": str(v) for k, v in FAST.items()}
    env["EDGETRACE_ARM_PORT"] = str(port)
    return env


@pytest.fixture
def fake() -> Iterator[FakeController]:
    with FakeController() as controller:
        yield controller


@pytest.fixture
def settings(fake: FakeController) -> ArmSettings:
    return fast_settings(fake.port)


def fast_settings(port: int, **overrides: Any) -> ArmSettings:
    return ArmSettings.from_env({}, port=port, **{**FAST, **overrides})
