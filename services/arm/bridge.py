"""The arm bridge service: the ABB IRB120 backend served on the rig's arm keys by edgetrace.shared.arm_server,
exactly as the sim service serves its simulated arm. ``frames`` in tap events is 0: the USB camera is
read by the pins service, not here."""

from __future__ import annotations

import logging
from collections.abc import Callable

from edgetrace.services.arm.abb_arm import AbbArm
from edgetrace.services.arm.settings import ArmSettings
from edgetrace.shared import keys
from edgetrace.shared.arm_server import ArmServer
from edgetrace.shared.bus import Bus
from edgetrace.shared.config import rig_name
from edgetrace.shared.errors import HardwareError

log = logging.getLogger(__name__)


def setup(bus: Bus) -> Callable[[], None]:
    """run_service's setup: connect to the controller (or retry on the first request) and serve."""
    settings = ArmSettings.from_env()
    rig = rig_name()
    arm = AbbArm(settings)
    try:
        arm.connect()
    except HardwareError as exc:
        log.warning("%s; the bridge will connect on the first request", exc)
    ArmServer(arm, bus.publisher(keys.tap_events(rig))).declare(bus, rig)
    log.info("arm bridge for rig %r, controller %s:%d", rig, settings.host, settings.port)
    return arm.disconnect
