"""The pins service as a process, through a real zenoh router, with the sim service publishing frames."""

from __future__ import annotations

import numpy as np
import pytest

from edgetrace.shared import keys
from edgetrace.shared.errors import RemoteError
from edgetrace.shared.messages import Array
from edgetrace.shared.rig_messages import (
    Empty,
    Frame,
    NeutralReply,
    Pose,
    TapReply,
    TapRequest,
    TapTaxels,
    TaxelsRequest,
    Truth,
)
from edgetrace.shared.sim_messages import SetStimulus

pytestmark = pytest.mark.integration
RIG = "sim"
PINS_ENV: dict[str, str] = {}  # the defaults: every pin of the sim's frames is found (see test_on_sim)


def tap_taxels(bus, pose: Pose) -> tuple[TapReply, TapTaxels]:
    reply = bus.request(keys.arm(RIG, "tap"), TapRequest(pose=pose), TapReply, timeout_s=20.0)
    taxels = bus.request(keys.tap_taxels(RIG, reply.tap_id), TaxelsRequest(timeout_s=10.0), TapTaxels,
                         timeout_s=15.0)
    return reply, taxels


def test_taxels_arrive_and_repeat_for_the_same_seed(router, bus):
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins", **PINS_ENV)
    runs = []
    for _ in range(2):
        bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="circle", seed=5), Truth, timeout_s=20.0)
        taps = [tap_taxels(bus, Pose(x_mm=x, y_mm=0.0)) for x in (-6.0, -1.0)]
        runs.append(taps)
    for (reply, got), (_, again) in zip(runs[0], runs[1], strict=True):
        assert got.tap_id == reply.tap_id
        assert got.frames_used == reply.frames and got.taxels.shape == [254]
        assert 0 <= got.peak_frame < got.frames_used
        values = got.taxels.numpy()
        assert np.all(np.isfinite(values)) and np.abs(values).max() > 0.5
        np.testing.assert_array_equal(values, again.taxels.numpy())
    neutral = bus.request(keys.neutral(RIG), Empty(), NeutralReply, timeout_s=10.0)
    assert neutral.pins_found == 127


def test_bad_input_is_refused_and_the_service_keeps_serving(router, bus):
    router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins", **PINS_ENV)
    reply, _ = tap_taxels(bus, Pose(x_mm=-3.0, y_mm=0.0))
    with pytest.raises(RemoteError, match="tap 999 not complete") as info:
        bus.request(keys.tap_taxels(RIG, 999), TaxelsRequest(timeout_s=0.3), TapTaxels, timeout_s=5.0)
    assert info.value.code == "timeout"
    publish = bus.publisher(keys.frames(RIG))
    blank = Frame(tap_id=reply.tap_id, index=99, stamp_s=0.0, image=Array.of(np.zeros((320, 320), np.uint8)))
    publish(blank)
    publish(Frame(tap_id=12345, index=0, stamp_s=0.0, image=Array.of(np.zeros((8, 8), np.float32))))
    _, after = tap_taxels(bus, Pose(x_mm=-3.0, y_mm=1.0))
    assert after.pins_found > 0 and after.tap_id == reply.tap_id + 1


def test_a_restarted_sim_service_begins_tap_ids_afresh(router, bus):
    """Tap ids restart at 1 with the rig service: the pins service takes the new tap 1 as a fresh tap."""
    sim = router.spawn("edgetrace.sim", wait_for="sim")
    router.spawn("edgetrace.services.pins", wait_for="pins", **PINS_ENV)
    first, before = tap_taxels(bus, Pose(x_mm=-6.0, y_mm=0.0))
    sim.terminate()
    sim.wait(timeout=10)
    router.spawn("edgetrace.sim", wait_for="sim")
    again, after = tap_taxels(bus, Pose(x_mm=-1.0, y_mm=0.0))
    assert again.tap_id == first.tap_id == after.tap_id
    assert after.frames_used == again.frames
    assert not np.allclose(after.taxels.numpy(), before.taxels.numpy())


def test_the_pin_count_is_whatever_the_sensor_has(router, bus):
    """On a 331-pin sim the taxels are 662 numbers; after the sim changes to a 91-pin sensor and the
    neutral is recaptured, 182."""
    router.spawn("edgetrace.sim", wait_for="sim", EDGETRACE_SIM_SENSOR="tactip-331",
                 EDGETRACE_SIM_STIMULUS="circle")
    router.spawn("edgetrace.services.pins", wait_for="pins", **PINS_ENV)
    truth = bus.request(keys.sim_truth(RIG), Empty(), Truth, timeout_s=10.0)
    assert truth.sensor["pins"] == 331
    _, dense = tap_taxels(bus, Pose(x_mm=-2.0, y_mm=0.0))
    assert dense.taxels.shape == [662] and dense.pins_found == 331
    assert np.abs(dense.taxels.numpy()).max() > 0.5
    truth = bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="polygon:4@mid", seed=2,
                                                            sensor="stiff-small"), Truth, timeout_s=20.0)
    assert truth.sensor["pins"] == 91 and truth.name == "polygon-4" and truth.shape["family"] == "polygon"
    bus.request(keys.neutral(RIG), Empty(), NeutralReply, timeout_s=10.0)
    _, coarse = tap_taxels(bus, Pose(x_mm=-2.0, y_mm=0.0))
    assert coarse.taxels.shape == [182] and coarse.pins_found == 91
    with pytest.raises(RemoteError) as err:
        bus.request(keys.sim_stimulus(RIG), SetStimulus(stimulus="circle", sensor="tactip-999"), Truth)
    assert err.value.code == "bad_config" and err.value.field == "sensor"
    assert bus.request(keys.sim_truth(RIG), Empty(), Truth).sensor["name"] == "stiff-small"  # unchanged
