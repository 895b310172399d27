"""The simulated rig in-process: a kinematic TacTip over a PyBullet stimulus, tapping and rendering frames.

    rig = SimRig("circle", seed=1)                      # today's sensor ("default")
    rig = SimRig("star:3", seed=1, sensor="random:12")  # a procedural shape on a randomly drawn sensor
    tap = rig.tap(Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0))   # SimTap(frames, pins_px, pose)

A tap starts ``clearance_mm`` above the highest top (frame 0 is out of contact), presses to
``depth_mm`` below z = 0 (the stimulus top at the start point, fixed in the work frame) and comes back.
The sensor is a ``edgetrace.sim.sensor.SensorProfile`` (pins, image, noise, magnitudes, skin memory, robot
error). Noise, all drawn from the seed: robot position and angle, tap depth, per-pin jitter, camera noise, and
with profiles that have them, whole-frame shake and the neutral's creep.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from edgetrace.shared.config import from_env
from edgetrace.shared.errors import ConfigError, SafetyError
from edgetrace.shared.limits import TAP_DEPTH_TEXT, check_tap_depth, is_tap_depth
from edgetrace.shared.messages import Array
from edgetrace.shared.rig_messages import Pose, Truth
from edgetrace.sim import stimuli
from edgetrace.sim.camera import Camera, Optics
from edgetrace.sim.sensor import MIN_SPACING_PX, REFERENCE_RINGS, SensorProfile
from edgetrace.sim.sensor import profile as named_profile
from edgetrace.sim.stimuli import Stimulus
from edgetrace.sim.tactip import Mechanics, TacTip
from edgetrace.sim.world import World

ENV_PREFIX = "EDGETRACE_SIM_"
WORKSPACE_MM = ((-150.0, 150.0), (-150.0, 150.0))
CREEP_MEMORY = 0.99  # the neutral's drift is a slow mean-reverting walk: it wanders ~7 steps' worth


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """Everything tunable about the sim (env ``EDGETRACE_SIM_<FIELD>``); ``noise_scale`` scales all noise.

    ``sensor`` picks the sensor: ``default`` is today's, built from the fields below (width … gel_push_mm);
    a named profile (edgetrace.sim.sensor.PROFILES) or ``random:SEED`` replaces those sensor fields with its
    own, except that noise_scale, grid_mm and the mechanics' base lengths (which its magnitudes multiply)
    apply."""

    stimulus: str = "circle"
    sensor: str = "default"
    seed: int = 0
    width: int = 320
    height: int = 320
    frames_per_tap: int = 14  # 5 mm down and up at ~25 mm/s (0.4 s) plus a dwell, at a camera's 30 fps
    depth_mm: float = 4.0
    clearance_mm: float = 1.0
    noise_scale: float = 1.0
    pin_noise_px: float = 0.72
    camera_noise_gray: float = 3.0
    robot_noise_mm: float = 0.05
    robot_noise_rad: float = 0.001
    depth_jitter_mm: float = 0.05
    grid_mm: float = 0.5
    heightfield_mm: float = 0.5
    membrane_sigma_mm: float = 1.5  # the ~1 mm skin over gel spreads an edge's cliff over a few mm
    stalk_mm: float = 3.0
    gel_push_mm: float = 5.0

    def __post_init__(self) -> None:
        checks = [
            ("width", 64 <= self.width <= 640, "in [64, 640] px"),
            ("height", 64 <= self.height <= 480, "in [64, 480] px"),
            ("frames_per_tap", 5 <= self.frames_per_tap <= 60, "in [5, 60]"),
            ("depth_mm", is_tap_depth(self.depth_mm), TAP_DEPTH_TEXT),
            ("clearance_mm", 0.2 <= self.clearance_mm <= 20, "in [0.2, 20] mm"),
            ("noise_scale", 0 <= self.noise_scale <= 10, "in [0, 10]"),
            ("pin_noise_px", 0 <= self.pin_noise_px <= 10, "in [0, 10] px"),
            ("camera_noise_gray", 0 <= self.camera_noise_gray <= 50, "in [0, 50] grey levels"),
            ("robot_noise_mm", 0 <= self.robot_noise_mm <= 2, "in [0, 2] mm"),
            ("robot_noise_rad", 0 <= self.robot_noise_rad <= 0.1, "in [0, 0.1] rad"),
            ("depth_jitter_mm", 0 <= self.depth_jitter_mm <= 1, "in [0, 1] mm"),
            ("grid_mm", 0.2 <= self.grid_mm <= 1.0, "in [0.2, 1] mm"),
            ("heightfield_mm", 0.2 <= self.heightfield_mm <= 1.0, "in [0.2, 1] mm"),
            ("membrane_sigma_mm", 0.3 <= self.membrane_sigma_mm <= 5, "in [0.3, 5] mm"),
            ("stalk_mm", 0 <= self.stalk_mm <= 6, "in [0, 6] mm"),
            ("gel_push_mm", 0 <= self.gel_push_mm <= 10, "in [0, 10] mm"),
        ]
        for name, ok, want in checks:
            value = getattr(self, name)
            if (isinstance(value, float) and not math.isfinite(value)) or not ok:
                raise ValueError(f"{ENV_PREFIX}{name.upper()} must be {want}; got {value}")
        if self.sensor.strip() != "default":
            try:
                named_profile(self.sensor)
            except ConfigError as exc:
                raise ValueError(f"{ENV_PREFIX}SENSOR: {exc.message}") from None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> SimSettings:
        return from_env(cls, ENV_PREFIX, env, **overrides)

    def mechanics(self, profile: SensorProfile) -> Mechanics:
        """The dome of ``profile``: its rings, these base lengths times its magnitudes; stalks and the gel's
        sideways bound scale with the pin spacing (shorter pins on denser tips). A longer stalk (tilt > 1)
        answers a gentle slope more but saturates at the same sideways swing (a smaller tilt limit), so
        neighbouring pins still never pass through each other."""
        mag, rings = profile.magnitudes, profile.layout.rings
        spacing = REFERENCE_RINGS / rings
        max_tilt = Mechanics.max_tilt_deg
        if mag.tilt > 1:
            max_tilt = math.degrees(math.asin(math.sin(math.radians(max_tilt)) / mag.tilt))
        return Mechanics(
            max_tilt_deg=max_tilt,
            rings=rings,
            grid_mm=self.grid_mm,
            membrane_sigma_mm=self.membrane_sigma_mm * mag.skin,
            stalk_mm=self.stalk_mm * mag.tilt * spacing,
            gel_push_mm=self.gel_push_mm * mag.gel,
            gel_max_mm=Mechanics.gel_max_mm * spacing,
            coupling_mm=self.membrane_sigma_mm * spacing,
        )

    def optics(self, profile: SensorProfile, spacing_px: float = 0.0) -> Optics:
        """The camera of ``profile``, its noise and flicker scaled by ``noise_scale``."""
        im, noise = profile.imaging, profile.noise
        return Optics(
            width=im.width, height=im.height, noise_gray=noise.camera_gray * self.noise_scale,
            distortion=im.distortion, flicker=noise.flicker * self.noise_scale, spacing_px=spacing_px,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class SimTap:
    """One tap: its frames (uint8 H×W), the true pin centres (F×P×2 px, x then y, the frame's shake
    included), the pose reached, and each frame's camera shake (F×2 px; None without shake)."""

    frames: list[np.ndarray]
    pins_px: np.ndarray
    pose: Pose
    depth_mm: float = 0.0
    shake_px: np.ndarray | None = None


def check_pose(pose: Pose) -> None:
    """Refuse poses outside the sim's workspace box (x, y in [-150, 150] mm) with SafetyError."""
    for value, (lo, hi), name in ((pose.x_mm, WORKSPACE_MM[0], "x_mm"), (pose.y_mm, WORKSPACE_MM[1], "y_mm")):
        if not lo <= value <= hi:
            raise SafetyError(
                f"{value:.2f} mm is outside the sim workspace [{lo}, {hi}] mm", field=f"pose.{name}"
            )


def sensor_profile(settings: SimSettings, spec: str | SensorProfile | None = None) -> SensorProfile:
    """The sensor ``spec`` names (``settings.sensor`` when None); ``default`` is built from ``settings``."""
    return named_profile(settings.sensor if spec is None else spec, settings)


def resolve(stimulus: str | Path | Stimulus | None) -> Stimulus | None:
    """A Stimulus from a built-in name, a JSON path, an instance, or None / "none" for an empty world."""
    if stimulus is None or isinstance(stimulus, Stimulus):
        return stimulus
    if str(stimulus) == "none":
        return None
    return stimuli.load(stimulus)


def build_camera(settings: SimSettings, profile: SensorProfile, tips_rest: np.ndarray,
                 rng: np.random.Generator) -> Camera:
    """The profile's camera, refusing a layout whose pins it could not tell apart (ConfigError)."""
    spacing = Camera.spacing_px(Camera.project_with(settings.optics(profile), tips_rest))
    if spacing < MIN_SPACING_PX:
        im = profile.imaging
        raise ConfigError(
            f"sensor {profile.name}: its {profile.pins} pins are only {spacing:.1f} px apart in a "
            f"{im.width}×{im.height} image (at least {MIN_SPACING_PX} px needed); use a larger image, less "
            "distortion or fewer rings", field="sensor")
    return Camera(settings.optics(profile, spacing), rng)


class SimRig:
    """The simulated TacTip on a kinematic arm over one stimulus; every random draw comes from ``seed``.

    ``sensor`` (a spec for edgetrace.sim.sensor.profile, or a SensorProfile) overrides ``settings.sensor``."""

    def __init__(
        self, stimulus: str | Path | Stimulus | None, *, seed: int = 0, settings: SimSettings | None = None,
        sensor: str | SensorProfile | None = None,
    ) -> None:
        self.settings = s = settings or SimSettings()
        self.profile = sensor_profile(s, sensor)
        self.tactip = TacTip(s.mechanics(self.profile))
        # the first three streams are the ones the sim always had: the default sensor's draws are unchanged
        robot, pins, camera, drift = (np.random.default_rng(q) for q in np.random.SeedSequence(seed).spawn(4))
        self._robot_rng, self._pin_rng, self._drift_rng = robot, pins, drift
        self.camera = build_camera(s, self.profile, self.tactip.tips_rest, camera)
        self.stimulus = resolve(stimulus)
        self.world = World(self.stimulus, cell_mm=s.heightfield_mm)
        self.pose = Pose(x_mm=0.0, y_mm=0.0, theta_rad=0.0)
        self.rest_px = self.camera.project(self.tactip.tips_rest)
        self._drift = np.zeros(4)  # the neutral's creep: shift x, y, stretch, twist (px at the rim)
        self._residual = np.zeros_like(self.rest_px)  # what the skin still holds of the previous tap

    @property
    def frames_per_tap(self) -> int:
        return self.profile.imaging.frames_per_tap

    def __enter__(self) -> SimRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.world.close()

    def load(self, stimulus: str | Path | Stimulus | None) -> None:
        """Replace the stimulus (None or "none" empties the world)."""
        new = resolve(stimulus)
        world = World(new, cell_mm=self.settings.heightfield_mm)
        self.world.close()
        self.stimulus, self.world = new, world

    def move(self, pose: Pose) -> Pose:
        """Move (in the air) to ``pose``; return the pose reached, with robot noise."""
        check_pose(pose)
        self.pose = self._reached(pose)
        return self.pose

    def _reached(self, pose: Pose) -> Pose:
        robot = self.profile.robot
        k = self.settings.noise_scale
        dx, dy = self._robot_rng.normal(0.0, robot.position_mm * k, size=2) if k > 0 else (0.0, 0.0)
        dt = self._robot_rng.normal(0.0, robot.angle_rad * k) if k > 0 else 0.0
        return Pose(
            x_mm=pose.x_mm + float(dx), y_mm=pose.y_mm + float(dy), theta_rad=pose.theta_rad + float(dt)
        )

    def press_profile(self, depth_mm: float) -> np.ndarray:
        """Apex height (mm, work frame) at each frame: down from the clearance, a dwell at depth, back up.

        The arm moves at constant speed (a 5 mm tap at ~25 mm/s is 0.2 s each way, six frames of a
        30 fps camera), so the apex descends linearly, dwells about two frames at depth and returns;
        frames 0 and the last are at the clearance height, out of contact."""
        n = self.frames_per_tap
        start = max(0.0, self.world.top_max_mm) + self.settings.clearance_mm
        step = np.minimum(np.arange(n), n - 1 - np.arange(n))  # frames from the nearer end: symmetric
        press = np.clip(1.15 * 2.0 * step / (n - 1), 0.0, 1.0)
        press[0] = press[-1] = 0.0
        return start - (start + depth_mm) * press

    def tap(self, pose: Pose, depth_mm: float | None = None) -> SimTap:
        """Tap at ``pose`` to ``depth_mm`` below z = 0 (the settings' depth unless given)."""
        s = self.settings
        check_pose(pose)
        reached = self._reached(pose)
        depth = s.depth_mm if depth_mm is None else float(depth_mm)
        check_tap_depth(depth, "tap depth", partial(SafetyError, field="depth_mm"))
        if s.noise_scale > 0:
            depth += float(self._robot_rng.normal(0.0, self.profile.robot.depth_mm * s.noise_scale))
        # the press goes down and up through the same heights: the mechanics of each height once
        heights, each = np.unique(self.press_profile(depth), return_inverse=True)
        pen = self.tactip.penetration(
            self.world, np.array([reached.x_mm, reached.y_mm]), reached.theta_rad, heights
        )
        compliance = self.stimulus.compliance if self.stimulus is not None else 0.0
        tips = self.tactip.pin_tips(pen, compliance)[each]
        self.pose = reached
        return self._shoot(self._remember(self.camera.project(tips)), reached, depth)

    def neutral(self) -> SimTap:
        """One frame with the sensor out of contact (showing the neutral's creep and the skin's residue)."""
        pins = self.camera.project(self.tactip.tips_rest[None, :, :]) + self._residual + self._creep_field()
        return self._shoot(pins, self.pose, 0.0)

    def _remember(self, pins: np.ndarray) -> np.ndarray:
        """A tap's pins (F × P × 2 px) with the skin's memory: the residue of the previous tap relaxing
        over this one (hysteresis), and the neutral's creep, one random-walk step per tap."""
        memory, k = self.profile.memory, self.settings.noise_scale
        if memory.hysteresis > 0:
            disp = pins - self.rest_px
            fade = 1.0 - np.arange(len(pins)) / max(len(pins) - 1, 1)
            pins = pins + fade[:, None, None] * self._residual
            peak = int(np.argmax(np.linalg.norm(disp, axis=2).mean(axis=1)))
            self._residual = memory.hysteresis * disp[peak]
        if memory.creep_px > 0 and k > 0:
            step = self._drift_rng.standard_normal(4)
            self._drift = CREEP_MEMORY * self._drift + memory.creep_px * k * step
            pins = pins + self._creep_field()
        return pins

    def _creep_field(self) -> np.ndarray:
        """The neutral's drift at each pin (P × 2 px): a shift plus a stretch and a twist about the centre."""
        if not self._drift.any():
            return np.zeros_like(self.rest_px)
        rel = (self.rest_px - np.array(self.camera.centre_px)) / self.camera.optics.rim_px
        tx, ty, stretch, twist = self._drift
        return np.array([tx, ty]) + stretch * rel + twist * np.c_[-rel[:, 1], rel[:, 0]]

    def _shoot(self, pins: np.ndarray, pose: Pose, depth: float) -> SimTap:
        """Add pin jitter and the whole frame's shake to the pins (F × P × 2 px) and render them."""
        s = self.settings
        sigma = self.profile.noise.pin_jitter_px * s.noise_scale
        if sigma > 0:
            pins = pins + self._pin_rng.normal(0.0, sigma, size=pins.shape)
        shake = self.profile.noise.shake_px * s.noise_scale
        shifts = None
        if shake > 0:
            shifts = self._drift_rng.normal(0.0, shake, size=(len(pins), 2))
            pins = pins + shifts[:, None, :]
        frames = self.camera.render(pins, shifts)
        return SimTap(frames=frames, pins_px=pins, pose=pose, depth_mm=depth, shake_px=shifts)

    def truth(self) -> Truth:
        """The ground truth for scoring: the outline in the work frame (empty for an empty world)."""
        st = self.stimulus
        info = self.profile.as_dict()
        if st is None:
            return Truth(
                name="none",
                outline_mm=Array.of(np.zeros((0, 2))),
                height_mm=0.0,
                start_mm=Array.of(np.zeros(2)),
                sensor=info,
            )
        return Truth(
            name=st.name,
            outline_mm=Array.of(st.outline_mm),
            height_mm=st.height_mm,
            start_mm=Array.of(np.zeros(2)),
            sensor=info,
            shape=dict(st.info),
        )
