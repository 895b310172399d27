"""The TacTip's internal camera: a pinhole looking down the dome, rendering pins as bright blurred dots.

Frames look like the real sensor's: white dots on a dark, unevenly lit background, the bright rim of the
tip at the edge of the view, sensor noise. Dots are sub-pixel blurred spots whose cores saturate;
the true centres are returned alongside so the pin extractor can be tested against them. Optional, per
sensor: radial lens distortion, illumination flicker (each frame's gain) and whole-frame shake (the
image shifted by a sub-pixel offset each frame).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from scipy.spatial import cKDTree


@dataclasses.dataclass(frozen=True)
class Optics:
    """Image size and the camera's place: ``height_mm`` above the dome apex, on the dome's axis; radial
    ``distortion`` k1, per-frame gain s.d. ``flicker``; ``spacing_px`` (the rest pins' smallest gap, 0 =
    unknown) keeps dots of dense layouts apart."""

    width: int = 320
    height: int = 320
    height_mm: float = 40.0
    radius_mm: float = 20.0
    noise_gray: float = 3.0
    distortion: float = 0.0
    flicker: float = 0.01
    spacing_px: float = 0.0

    @property
    def rim_px(self) -> float:
        """Radius (px) of the tip's bright rim in the image."""
        return 0.47 * min(self.width, self.height)

    @property
    def focal_px(self) -> float:
        """Focal length in px: the rim (radius_mm above the apex) fills 94% of the shorter side."""
        return 0.47 * min(self.width, self.height) * (self.height_mm - self.radius_mm) / self.radius_mm

    @property
    def centre_px(self) -> tuple[float, float]:
        return self.width / 2 - 0.5 + 0.01 * self.width, self.height / 2 - 0.5 - 0.008 * self.height


DOT_SHARE_OF_SPACING = 0.13  # dense layouts' dots shrink to keep the 127-pin tip's gaps (2.08 / 16.1 px)


class Camera:
    """Projects pin tips to pixels and renders frames; its noise comes from ``rng``."""

    NOISE_BANK = 3
    NOISE_PAD = 48

    def __init__(self, optics: Optics, rng: np.random.Generator) -> None:
        self.optics = o = optics
        self.rng = rng
        self.background = self._background()
        pad = self.NOISE_PAD
        bank = rng.standard_normal((self.NOISE_BANK, o.height + pad, o.width + pad), dtype=np.float32)
        self._bank = bank.astype(np.float64) * o.noise_gray
        # a pin's white tip is ~1.2 mm across against ~4 mm spacing: neighbouring dots keep a dark gap
        sigma = 0.0065 * min(o.width, o.height)
        if o.spacing_px > 0:
            sigma = min(sigma, DOT_SHARE_OF_SPACING * o.spacing_px)
        self.dot_sigma_px = max(1.0, sigma)

    def _background(self) -> np.ndarray:
        """Dark, unevenly lit interior with the bright rim of the tip and the black housing outside it."""
        o = self.optics
        cx, cy = self.centre_px
        yy, xx = np.mgrid[0 : o.height, 0 : o.width].astype(np.float32)
        rim = 0.47 * min(o.width, o.height)
        rr = np.hypot(xx - cx, yy - cy)
        lx, ly = cx - 0.18 * rim, cy + 0.12 * rim
        glow = 22.0 * np.exp(-((xx - lx) ** 2 + (yy - ly) ** 2) / (2 * (0.7 * rim) ** 2))
        base = 14.0 + glow + 6.0 * (rr / rim) ** 2
        ring = 70.0 * np.exp(-((rr - rim) ** 2) / (2 * (0.018 * rim + 0.6) ** 2))
        outside = np.clip((rr - rim) / (0.03 * rim + 1.0), 0.0, 1.0)
        return (base * (1 - outside) + 5.0 * outside + ring).astype(np.float64)

    @property
    def centre_px(self) -> tuple[float, float]:
        return self.optics.centre_px

    def project(self, tips: np.ndarray) -> np.ndarray:
        """Pixel (x, y) of sensor-frame points (… × 3): image x along sensor x, image y along sensor -y."""
        return self.project_with(self.optics, tips)

    @staticmethod
    def project_with(o: Optics, tips: np.ndarray) -> np.ndarray:
        """``project`` through optics ``o``: a pinhole, then the radial lens distortion if any."""
        cx, cy = o.centre_px
        depth = o.height_mm - tips[..., 2]
        px = np.stack(
            [cx + o.focal_px * tips[..., 0] / depth, cy - o.focal_px * tips[..., 1] / depth], axis=-1
        )
        if o.distortion == 0.0:
            return px
        centre = np.array([cx, cy])
        rel = px - centre
        r2 = np.sum(rel**2, axis=-1, keepdims=True) / o.rim_px**2
        return centre + rel * (1.0 + o.distortion * r2)

    @staticmethod
    def spacing_px(pins_px: np.ndarray) -> float:
        """Smallest distance (px) between two of these pins (P × 2)."""
        dist, _ = cKDTree(pins_px).query(pins_px, k=2)
        return float(dist[:, 1].min())

    def render(self, pins_px: np.ndarray, shifts_px: np.ndarray | None = None) -> list[np.ndarray]:
        """One uint8 frame per row of ``pins_px`` (F × P × 2): each pin a bright blurred dot.

        Each dot is a Gaussian spot sampled exactly at its sub-pixel centre and stamped (one separable
        sprite per pin, all frames at once), bright enough that its core saturates the sensor as the real
        pins' white tips do; its centroid is the true pin centre. ``shifts_px`` (F × 2), the whole frame's
        shake, moves the lit background with the pins (which already include it)."""
        o = self.optics
        frames_n = pins_px.shape[0]
        sigma = self.dot_sigma_px
        r = round(3.0 * sigma)
        off = np.arange(-r, r + 1)
        cx, cy = np.floor(pins_px[..., 0]).astype(np.int64), np.floor(pins_px[..., 1]).astype(np.int64)
        xs, ys = cx[..., None] + off, cy[..., None] + off
        gx = np.exp(-((xs - pins_px[..., 0, None]) ** 2) / (2 * sigma**2))
        gy = np.exp(-((ys - pins_px[..., 1, None]) ** 2) / (2 * sigma**2))
        gy *= self._brightness(pins_px)[..., None]
        gx *= (xs >= 0) & (xs < o.width)
        gy *= (ys >= 0) & (ys < o.height)
        idx = np.clip(ys, 0, o.height - 1)[..., :, None] * o.width + np.clip(xs, 0, o.width - 1)[..., None, :]
        spots = gy[..., :, None] * gx[..., None, :]
        out = []
        for f in range(frames_n):
            img = np.bincount(idx[f].ravel(), spots[f].ravel(), minlength=o.height * o.width)
            gain = float(1.0 + o.flicker * self.rng.standard_normal())
            lit = cv2.add(self._shifted(shifts_px[f]) if shifts_px is not None else self.background,
                          self._noise())
            out.append(cv2.addWeighted(img.reshape(o.height, o.width), gain, lit, gain, 0.0, dtype=cv2.CV_8U))
        return out

    def _shifted(self, shift_px: np.ndarray) -> np.ndarray:
        """The background moved by ``shift_px`` (x, y), sub-pixel, edges replicated."""
        o = self.optics
        m = np.array([[1.0, 0.0, float(shift_px[0])], [0.0, 1.0, float(shift_px[1])]])
        return cv2.warpAffine(self.background, m, (o.width, o.height), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)

    def _brightness(self, pins_px: np.ndarray) -> np.ndarray:
        """Peak brightness of each dot (grey levels before saturation): lit from the centre, dimmer
        towards the rim."""
        cx, cy = self.centre_px
        rim = 0.47 * min(self.optics.width, self.optics.height)
        rr = np.hypot(pins_px[..., 0] - cx, pins_px[..., 1] - cy) / rim
        return 330.0 - 110.0 * rr**2

    def _noise(self) -> np.ndarray:
        """Camera noise for one frame: a random crop of a pre-drawn bank, scaled to ``noise_gray``."""
        o = self.optics
        if o.noise_gray <= 0:
            return np.zeros((o.height, o.width))
        k = int(self.rng.integers(self.NOISE_BANK))
        oy, ox = self.rng.integers(0, self.NOISE_PAD, size=2)
        return self._bank[k, oy : oy + o.height, ox : ox + o.width]
