"""The sensor family: named profiles and seeded draws, validated, recorded, and each one's effects real."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from edgetrace.shared.errors import ConfigError
from edgetrace.shared.messages import decode, encode
from edgetrace.shared.rig_messages import Pose, Truth
from edgetrace.sim import sensor
from edgetrace.sim.rig import SimRig, SimSettings
from edgetrace.sim.sensor import Imaging, Layout, Memory, Noise, SensorProfile


def test_default_is_built_from_the_settings() -> None:
    s = SimSettings(width=400, frames_per_tap=9, pin_noise_px=0.5)
    p = sensor.profile("default", s)
    assert (p.imaging.width, p.imaging.frames_per_tap, p.noise.pin_jitter_px, p.pins) == (400, 9, 0.5, 127)
    assert sensor.profile(None).name == "default"


@pytest.mark.parametrize("name", sorted(sensor.PROFILES))
def test_named_profiles_build_a_rig_with_their_pin_count(name: str) -> None:
    p = sensor.profile(name)
    with SimRig(None, sensor=name) as rig:
        assert rig.tactip.pins == p.pins == len(rig.rest_px)
        neutral = rig.neutral()
        assert neutral.frames[0].shape == (p.imaging.height, p.imaging.width)
        assert neutral.pins_px.shape == (1, p.pins, 2)
    assert {p.pins for p in sensor.PROFILES.values()} >= {91, 127, 331}


def test_random_draws_are_seeded_valid_and_span_the_family() -> None:
    draws = [sensor.draw(seed) for seed in range(40)]
    assert sensor.draw(7) == sensor.profile("random:7") == draws[7]
    assert draws[1] != draws[2]
    assert {d.pins for d in draws} >= {91, 127, 331}
    assert all(min(d.imaging.width, d.imaging.height) >= 240 and max(d.imaging.width, d.imaging.height) <= 640
               for d in draws)
    assert all(5 <= d.imaging.frames_per_tap <= 30 for d in draws)
    assert all(0.2 <= d.noise.pin_jitter_px <= 2.0 for d in draws)
    assert all(0.5 <= m <= 2.0 for d in draws for m in dataclasses.astuple(d.magnitudes))
    assert all(d.robot.position_mm <= 0.2 and d.robot.angle_rad <= math.radians(0.5)
               and d.robot.depth_mm <= 0.3 for d in draws)
    assert all(sensor.min_spacing_px(d.layout.rings, min(d.imaging.width, d.imaging.height),
                                     d.imaging.distortion) >= sensor.MIN_SPACING_PX for d in draws)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Layout(rings=11), "layout.rings"),
        (lambda: Imaging(frames_per_tap=4), "imaging.frames_per_tap"),
        (lambda: Imaging(distortion=float("nan")), "imaging.distortion"),
        (lambda: Noise(shake_px=-1.0), "noise.shake_px"),
        (lambda: Memory(hysteresis=0.5), "memory.hysteresis"),
        (lambda: SensorProfile(name=""), "sensor name"),
    ],
)
def test_bad_profiles_are_refused_naming_the_field(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("spec", ["tactip-999", "random:x", "random:-1", "Random:1"])
def test_unknown_sensor_specs_say_what_is_allowed(spec: str) -> None:
    with pytest.raises(ConfigError, match="sensor") as err:
        sensor.profile(spec)
    assert err.value.field == "sensor"
    with pytest.raises(ConfigError, match="EDGETRACE_SIM_SENSOR"):
        SimSettings.from_env({"EDGETRACE_SIM_SENSOR": spec})


def test_the_sensor_comes_from_the_environment_and_is_recorded_in_truth() -> None:
    settings = SimSettings.from_env({"EDGETRACE_SIM_SENSOR": "tactip-331"})
    with SimRig("circle", settings=settings) as rig:
        truth = rig.truth()
    assert truth.sensor["name"] == "tactip-331" and truth.sensor["pins"] == 331
    assert truth.sensor["layout"] == {"rings": 10}
    again = decode(encode(truth), Truth)
    assert again.sensor == truth.sensor


def test_too_dense_a_layout_for_its_image_is_refused() -> None:
    dense = SensorProfile(name="dense", layout=Layout(rings=10), imaging=Imaging(width=160, height=160))
    with pytest.raises(ConfigError, match=r"331 pins are only .* px apart in a 160×160 image"):
        SimRig(None, sensor=dense)


def _quiet(**parts: object) -> SensorProfile:
    """The default sensor without pin jitter or robot error (one effect shows alone), changed by ``parts``."""
    base = SensorProfile(noise=Noise(pin_jitter_px=0.0, flicker=0.0), robot=sensor.Robot(0.0, 0.0, 0.0))
    return dataclasses.replace(base, **parts)  # type: ignore[arg-type]


def test_distortion_pulls_the_rim_pins_in_and_leaves_the_centre() -> None:
    with SimRig(None, sensor=_quiet()) as plain, \
            SimRig(None, sensor=_quiet(imaging=Imaging(distortion=-0.1))) as barrel:
        centre = np.array(plain.camera.centre_px)
        r0 = np.linalg.norm(plain.rest_px - centre, axis=1)
        r1 = np.linalg.norm(barrel.rest_px - centre, axis=1)
    assert r1[0] == pytest.approx(r0[0], abs=1e-9)
    outer = r0 > 0.8 * r0.max()
    np.testing.assert_allclose(r1[outer] / r0[outer], 1 - 0.1 * (r0[outer] / plain.camera.optics.rim_px) ** 2)


def test_shake_moves_every_pin_of_a_frame_together() -> None:
    shaky = _quiet(noise=Noise(pin_jitter_px=0.0, shake_px=1.0, flicker=0.0))
    with SimRig(None, seed=3, sensor=shaky) as rig:
        tap = rig.tap(Pose(x_mm=0.0, y_mm=0.0))
    shift = tap.pins_px - rig.rest_px
    assert np.allclose(shift, shift[:, :1, :], atol=1e-9)  # one offset per frame, the same for all pins
    assert 0.3 < float(np.std(shift[:, 0, :])) < 3.0


def test_creep_drifts_the_neutral_and_hysteresis_carries_a_tap_into_the_next() -> None:
    creep = _quiet(memory=Memory(creep_px=0.5))
    with SimRig(None, seed=1, sensor=creep) as rig:
        first = rig.neutral().pins_px[0]
        for _ in range(20):
            rig.tap(Pose(x_mm=0.0, y_mm=0.0))
        drift = np.abs(rig.neutral().pins_px[0] - first).max()
    assert drift > 0.5
    sticky = _quiet(memory=Memory(hysteresis=0.2))
    with SimRig("circle", seed=1, sensor=sticky) as a, SimRig("circle", seed=1, sensor=_quiet()) as b:
        for rig in (a, b):
            rig.tap(Pose(x_mm=-5.0, y_mm=0.0))  # a press on the object: the sticky skin remembers it
        after_a, after_b = a.tap(Pose(x_mm=-5.0, y_mm=0.0)), b.tap(Pose(x_mm=-5.0, y_mm=0.0))
    residue = (after_a.pins_px - after_b.pins_px)[0]
    assert np.abs(residue).max() > 0.5  # frame 0 of the next tap still holds the previous press
    assert np.abs(after_a.pins_px[-1] - after_b.pins_px[-1]).max() < 1e-9  # relaxed by the tap's end


def test_magnitudes_scale_the_displacements() -> None:
    def peak(profile: SensorProfile) -> float:
        with SimRig("circle", seed=0, sensor=profile) as rig:
            tap = rig.tap(Pose(x_mm=-2.0, y_mm=0.0))
        return float(np.abs(tap.pins_px - tap.pins_px[0]).max())

    small = peak(_quiet(magnitudes=sensor.Magnitudes(tilt=0.5, gel=0.5, skin=1.0)))
    normal = peak(_quiet())
    large = peak(_quiet(magnitudes=sensor.Magnitudes(tilt=2.0, gel=2.0, skin=1.0)))
    assert small < normal < large


@pytest.mark.parametrize("rings", [6, 10])
@pytest.mark.parametrize("mag", [(2.0, 0.5, 0.5), (2.0, 2.0, 0.5)], ids=["long stalks", "and much gel"])
def test_neighbouring_pins_never_pass_through_each_other(rings: int, mag: tuple[float, float, float]) -> None:
    """At the family's extremes (stalk tilt ×2 on a skin that spreads half as far) neighbours still keep
    half their rest distance in presses across the edge (the default sensor keeps 0.58 of it)."""
    from scipy.spatial import cKDTree

    profile = _quiet(layout=Layout(rings=rings), imaging=Imaging(width=480, height=480),
                     magnitudes=sensor.Magnitudes(*mag))
    with SimRig("circle", seed=0, sensor=profile) as rig:
        tree = cKDTree(rig.rest_px)
        spacing = float(np.median(tree.query(rig.rest_px, k=2)[0][:, 1]))
        pairs = tree.query_pairs(1.6 * spacing, output_type="ndarray")
        rest = np.linalg.norm(rig.rest_px[pairs[:, 0]] - rig.rest_px[pairs[:, 1]], axis=1)
        closest = 1.0
        for x in (-3.0, -1.0, 0.0, 1.0, 3.0):
            tap = rig.tap(Pose(x_mm=x, y_mm=0.0, theta_rad=0.4))
            gaps = np.linalg.norm(tap.pins_px[:, pairs[:, 0]] - tap.pins_px[:, pairs[:, 1]], axis=2) / rest
            closest = min(closest, float(gaps.min()))
    assert closest > 0.45


def test_drawn_cameras_resolve_their_pins_and_dense_tips_take_more_frames() -> None:
    for seed in range(200):
        d = sensor.draw(seed)
        side = min(d.imaging.width, d.imaging.height)
        spacing = sensor.min_spacing_px(d.layout.rings, side, d.imaging.distortion)
        need = max(sensor.MIN_SPACING_PX, sensor.JITTER_SPACINGS * d.noise.pin_jitter_px)
        assert spacing >= need - 0.5 or side >= 620  # (the sampled size is at least the one that resolves)
        assert d.imaging.frames_per_tap >= min(30, sensor.MIN_FRAMES_PER_RING * d.layout.rings - 6)
