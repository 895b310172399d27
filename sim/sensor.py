"""The sensor family: how one simulated TacTip differs from another, as a typed, validated profile.

    sensor.profile("default")      today's sensor, from the SimSettings (the paper figures' sensor)
    sensor.profile("tactip-331")   a named profile (see PROFILES)
    sensor.profile("random:7")     a seeded random draw spanning real TacTips (``draw(7)``)

A profile groups one dataclass per concept: the pin layout, the imaging (image size, lens distortion,
frames per tap), the noise (pin jitter, camera noise, whole-frame shake, illumination flicker), the
displacement magnitudes (stalk tilt, gel push, skin spread, as factors on the mechanics), the skin's
memory (creep of the neutral over a run, hysteresis between taps) and the robot's errors. ``as_dict``
records it, so a run can say which sensor it ran on. Every field is checked on construction.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from edgetrace.shared.errors import ConfigError

if TYPE_CHECKING:
    from edgetrace.sim.rig import SimSettings

RANDOM_PREFIX = "random:"
REFERENCE_RINGS = 6  # the paper's 127-pin tip: stalks and gel bounds scale with the spacing 6 / rings


def _check(owner: str, checks: list[tuple[str, Any, bool, str]]) -> None:
    """Raise ValueError naming ``owner.field`` for the first failed check (non-finite floats fail)."""
    for name, value, ok, want in checks:
        if (isinstance(value, float) and not math.isfinite(value)) or not ok:
            raise ValueError(f"sensor {owner}.{name} must be {want}; got {value!r}")


@dataclasses.dataclass(frozen=True)
class Layout:
    """The pins: a hexagonal lattice of ``rings`` rings round a centre pin (6 rings = 127 pins)."""

    rings: int = 6

    def __post_init__(self) -> None:
        _check("layout", [("rings", self.rings, isinstance(self.rings, int) and 3 <= self.rings <= 10,
                           "an integer in [3, 10] (37 to 331 pins)")])

    @property
    def pins(self) -> int:
        return 1 + 3 * self.rings * (self.rings + 1)


@dataclasses.dataclass(frozen=True)
class Imaging:
    """The internal camera: image size (px), radial lens distortion ``k1`` (a pixel at radius r from the
    centre moves to r (1 + k1 (r / rim)²); negative is barrel) and the frames it takes per tap."""

    width: int = 320
    height: int = 320
    distortion: float = 0.0
    frames_per_tap: int = 14

    def __post_init__(self) -> None:
        _check("imaging", [
            ("width", self.width, 64 <= self.width <= 1024, "in [64, 1024] px"),
            ("height", self.height, 64 <= self.height <= 1024, "in [64, 1024] px"),
            ("distortion", self.distortion, -0.3 <= self.distortion <= 0.3, "in [-0.3, 0.3]"),
            ("frames_per_tap", self.frames_per_tap, 5 <= self.frames_per_tap <= 60, "in [5, 60]"),
        ])


@dataclasses.dataclass(frozen=True)
class Noise:
    """Per-frame noise: pin jitter (px, each pin), camera noise (grey levels), whole-frame shake (px, the
    image's shift each frame) and illumination flicker (s.d. of each frame's gain)."""

    pin_jitter_px: float = 0.72
    camera_gray: float = 3.0
    shake_px: float = 0.0
    flicker: float = 0.01

    def __post_init__(self) -> None:
        _check("noise", [
            ("pin_jitter_px", self.pin_jitter_px, 0 <= self.pin_jitter_px <= 10, "in [0, 10] px"),
            ("camera_gray", self.camera_gray, 0 <= self.camera_gray <= 50, "in [0, 50] grey levels"),
            ("shake_px", self.shake_px, 0 <= self.shake_px <= 5, "in [0, 5] px"),
            ("flicker", self.flicker, 0 <= self.flicker <= 0.2, "in [0, 0.2]"),
        ])


@dataclasses.dataclass(frozen=True)
class Magnitudes:
    """Factors on the displacements: stalk tilt (stalk length), gel push, skin spread (membrane σ)."""

    tilt: float = 1.0
    gel: float = 1.0
    skin: float = 1.0

    def __post_init__(self) -> None:
        _check("magnitudes", [(name, getattr(self, name), 0.25 <= getattr(self, name) <= 4, "in [0.25, 4]")
                              for name in ("tilt", "gel", "skin")])


@dataclasses.dataclass(frozen=True)
class Memory:
    """The skin's memory: ``creep_px`` is each tap's random-walk step of the neutral's slow drift (shift,
    stretch, twist; px at the rim), ``hysteresis`` the share of the previous tap's peak displacement the
    skin still holds as the next tap starts (it relaxes over that tap)."""

    creep_px: float = 0.0
    hysteresis: float = 0.0

    def __post_init__(self) -> None:
        _check("memory", [
            ("creep_px", self.creep_px, 0 <= self.creep_px <= 1, "in [0, 1] px per tap"),
            ("hysteresis", self.hysteresis, 0 <= self.hysteresis <= 0.3, "in [0, 0.3]"),
        ])


@dataclasses.dataclass(frozen=True)
class Robot:
    """The arm's errors (s.d.): position (mm), angle (rad) and tap depth (mm)."""

    position_mm: float = 0.05
    angle_rad: float = 0.001
    depth_mm: float = 0.05

    def __post_init__(self) -> None:
        _check("robot", [
            ("position_mm", self.position_mm, 0 <= self.position_mm <= 2, "in [0, 2] mm"),
            ("angle_rad", self.angle_rad, 0 <= self.angle_rad <= 0.1, "in [0, 0.1] rad"),
            ("depth_mm", self.depth_mm, 0 <= self.depth_mm <= 1, "in [0, 1] mm"),
        ])


@dataclasses.dataclass(frozen=True)
class SensorProfile:
    """One simulated TacTip: its name and one part per concept (see the module docstring)."""

    name: str = "default"
    layout: Layout = dataclasses.field(default_factory=Layout)
    imaging: Imaging = dataclasses.field(default_factory=Imaging)
    noise: Noise = dataclasses.field(default_factory=Noise)
    magnitudes: Magnitudes = dataclasses.field(default_factory=Magnitudes)
    memory: Memory = dataclasses.field(default_factory=Memory)
    robot: Robot = dataclasses.field(default_factory=Robot)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"sensor name must be a non-empty string; got {self.name!r}")

    @property
    def pins(self) -> int:
        return self.layout.pins

    def as_dict(self) -> dict[str, Any]:
        """The profile as plain data (with its pin count), for the run record."""
        return {**dataclasses.asdict(self), "pins": self.pins}

    def with_pin_jitter(self, px: float) -> SensorProfile:
        """The same sensor at another pin jitter (e.g. paper-level 1 px, or twice that)."""
        return dataclasses.replace(self, noise=dataclasses.replace(self.noise, pin_jitter_px=px))

    @classmethod
    def from_settings(cls, s: SimSettings) -> SensorProfile:
        """The ``default`` sensor: today's, exactly as the settings describe it."""
        return cls(
            name="default",
            imaging=Imaging(width=s.width, height=s.height, frames_per_tap=s.frames_per_tap),
            noise=Noise(pin_jitter_px=s.pin_noise_px, camera_gray=s.camera_noise_gray),
            robot=Robot(position_mm=s.robot_noise_mm, angle_rad=s.robot_noise_rad,
                        depth_mm=s.depth_jitter_mm),
        )


PROFILES: dict[str, SensorProfile] = {
    # the paper's tip on a 640×480 camera at paper-level noise, with a little of everything real
    "tactip-127": SensorProfile(
        name="tactip-127",
        imaging=Imaging(width=640, height=480, distortion=-0.06, frames_per_tap=20),
        noise=Noise(pin_jitter_px=1.0, camera_gray=3.0, shake_px=0.2, flicker=0.02),
        memory=Memory(creep_px=0.02, hysteresis=0.03),
        robot=Robot(position_mm=0.05, angle_rad=0.002, depth_mm=0.05),
    ),
    # the 331-pin tip: denser, shorter pins
    "tactip-331": SensorProfile(
        name="tactip-331",
        layout=Layout(rings=10),
        imaging=Imaging(width=480, height=480, distortion=-0.08, frames_per_tap=20),
        noise=Noise(pin_jitter_px=0.8, camera_gray=3.0, shake_px=0.2, flicker=0.02),
        memory=Memory(creep_px=0.02, hysteresis=0.03),
    ),
    # a soft, worn tip on a poor camera and a sloppy arm
    "soft-noisy": SensorProfile(
        name="soft-noisy",
        imaging=Imaging(width=400, height=400, distortion=-0.1, frames_per_tap=12),
        noise=Noise(pin_jitter_px=1.8, camera_gray=6.0, shake_px=0.6, flicker=0.05),
        magnitudes=Magnitudes(tilt=1.3, gel=1.5, skin=1.6),
        memory=Memory(creep_px=0.1, hysteresis=0.1),
        robot=Robot(position_mm=0.2, angle_rad=math.radians(0.5), depth_mm=0.3),
    ),
    # a small stiff 91-pin tip on a small fast camera: small displacements, few frames
    "stiff-small": SensorProfile(
        name="stiff-small",
        layout=Layout(rings=5),
        imaging=Imaging(width=240, height=240, distortion=-0.15, frames_per_tap=8),
        noise=Noise(pin_jitter_px=0.5, camera_gray=2.0, shake_px=0.1, flicker=0.01),
        magnitudes=Magnitudes(tilt=0.5, gel=0.6, skin=0.6),
        robot=Robot(position_mm=0.1, angle_rad=0.004, depth_mm=0.1),
    ),
}

RINGS_DRAWN = (5, 6, 6, 6, 7, 8, 10)  # real tips: mostly the 127-pin one, then denser and coarser ones
MIN_SPACING_PX = 6.0  # neighbouring pins closer than this in the image cannot be told apart
JITTER_SPACINGS = 8.0  # a drawn camera resolves the pins to an eighth of their spacing (jitter ≤ spacing / 8)
MIN_FRAMES_PER_RING = 2  # frames per tap ≥ 2 × rings − 6 (a 331-pin tip's pins step less per frame)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw(seed: int, pin_jitter_px: float | None = None) -> SensorProfile:
    """A random TacTip from ``seed`` (the same seed, the same sensor), spanning real tips: 91–331 pins,
    240–640 px images (square or 4:3), distortion −0.12…0.05, 5–30 frames per tap, pin jitter 0.2–2 px,
    displacements ×0.5–2, creep and hysteresis, robot error ≤ 0.2 mm and 0.5°, depth error ≤ 0.3 mm.
    Drawn as real sensors are built: the image resolves the pins (neighbours at least MIN_SPACING_PX and
    JITTER_SPACINGS × the jitter apart) and a denser tip has a faster camera (MIN_FRAMES_PER_RING).
    ``pin_jitter_px`` fixes the jitter (a benchmark's noise level) and draws the rest as before."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ConfigError(f"a sensor seed must be an integer in [0, 2**63); got {seed!r}", field="sensor")
    rng = np.random.default_rng(np.random.SeedSequence([0x5E5, seed]))
    rings = int(rng.choice(RINGS_DRAWN))
    distortion = float(rng.uniform(-0.12, 0.05))
    jitter = _log_uniform(rng, 0.2, 2.0)
    if pin_jitter_px is not None:
        jitter = float(pin_jitter_px)
    square = bool(rng.random() < 0.5)
    lowest = 240
    need = max(MIN_SPACING_PX, JITTER_SPACINGS * jitter)
    while lowest < 640 and min_spacing_px(rings, lowest, distortion) < need:
        lowest += 20
    square = square or lowest * 4 // 3 > 640  # a 4:3 image's shorter side would not reach ``lowest``
    width = int(rng.integers(lowest if square else max(lowest * 4 // 3, 320), 641))
    height = width if square else max(240, round(width * 3 / 4))
    frames = int(rng.integers(max(5, min(30, MIN_FRAMES_PER_RING * rings - 6)), 31))
    return SensorProfile(
        name=f"random:{seed}",
        layout=Layout(rings=rings),
        imaging=Imaging(width=width, height=height, distortion=distortion, frames_per_tap=frames),
        noise=Noise(pin_jitter_px=jitter, camera_gray=float(rng.uniform(1.0, 8.0)),
                    shake_px=float(rng.uniform(0.0, 1.0)), flicker=float(rng.uniform(0.0, 0.05))),
        magnitudes=Magnitudes(tilt=_log_uniform(rng, 0.5, 2.0), gel=_log_uniform(rng, 0.5, 2.0),
                              skin=_log_uniform(rng, 0.5, 2.0)),
        memory=Memory(creep_px=float(rng.uniform(0.0, 0.1)), hysteresis=float(rng.uniform(0.0, 0.1))),
        robot=Robot(position_mm=float(rng.uniform(0.0, 0.2)),
                    angle_rad=float(rng.uniform(0.0, math.radians(0.5))),
                    depth_mm=float(rng.uniform(0.0, 0.3))),
    )


def min_spacing_px(rings: int, size_px: int, distortion: float) -> float:
    """Smallest distance (px) between neighbouring pins at rest on a square ``size_px`` image."""
    from edgetrace.sim.camera import Camera, Optics
    from edgetrace.sim.tactip import Mechanics, TacTip

    tips = TacTip.rest_tips(Mechanics(rings=rings, stalk_mm=3.0 * REFERENCE_RINGS / rings))
    optics = Optics(width=size_px, height=size_px, distortion=distortion)
    return Camera.spacing_px(Camera.project_with(optics, tips))


def profile(spec: str | SensorProfile | None, settings: SimSettings | None = None) -> SensorProfile:
    """The profile ``spec`` names: "default" (today's, from ``settings``), a name in PROFILES, or
    "random:SEED"; a SensorProfile is returned as it is. Anything else is a ConfigError naming the choices."""
    if isinstance(spec, SensorProfile):
        return spec
    key = "default" if spec is None else str(spec).strip()
    if key == "default":
        if settings is None:
            from edgetrace.sim.rig import SimSettings

            settings = SimSettings()
        return SensorProfile.from_settings(settings)
    if key in PROFILES:
        return PROFILES[key]
    if key.startswith(RANDOM_PREFIX):
        tail = key[len(RANDOM_PREFIX):]
        if not tail.isdigit():
            raise ConfigError(f"a random sensor is random:SEED with SEED a whole number; got {key!r}",
                              field="sensor")
        return draw(int(tail))
    raise ConfigError(f"unknown sensor {key!r}: use default, random:SEED, or one of {sorted(PROFILES)}",
                      field="sensor")
