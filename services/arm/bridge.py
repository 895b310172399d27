"""The arm bridge service: the ABB IRB120 backend served on the rig's arm keys by shared.arm_server,
exactly as the sim service serves its simulated arm. ``frames`` in tap events is 0: the USB camera is
read by the pins service, not here."""

from __future__ import annotations

import logging
from collections.abc import Callable

from services.arm.abb_arm import AbbArm
from services.arm.settings import ArmSettings
from shared import keys
from shared.arm_server import ArmServer
from shared.bus import Bus
from shared.config import rig_name
from shared.errors import HardwareError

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
