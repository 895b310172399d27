"""Camera shake, measured on the dome's rim: the static ring the camera sees outside the pins.

A shaking camera (or a loose mount) moves the whole image, pins and rim together, by a fraction of a pixel
to a pixel per frame. Across 127 pins that common shift is a large, structured error in 254 taxels,
which no per-taxel noise model absorbs. The rim does not move when the skin is pressed, so the image's
shift against the neutral frame, measured on the rim alone, is the shake; it is subtracted from the pins.

The shift is the least-squares image alignment (Lucas–Kanade) over the rim's pixels, a few Gauss–Newton
steps from zero: accurate to a few hundredths of a pixel for shifts of up to a few pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

STEPS = 3
MARGIN_SPACINGS = 1.5  # the rim region starts this many pin spacings beyond the outermost pin


class RimRegistration:
    """Measures each frame's shift (px, x then y) against the neutral frame on the rim outside the pins."""

    def __init__(self, neutral_image: np.ndarray, neutral_pins: np.ndarray) -> None:
        self.neutral = neutral_image.astype(np.float32)
        h, w = self.neutral.shape
        centre = neutral_pins.mean(axis=0)
        dist = np.linalg.norm(neutral_pins - centre, axis=1)
        spacing = _spacing(neutral_pins)
        yy, xx = np.mgrid[0:h, 0:w]
        outside = np.hypot(xx - centre[0], yy - centre[1]) > dist.max() + MARGIN_SPACINGS * spacing
        gy, gx = (np.asarray(g, dtype=np.float32) for g in np.gradient(self.neutral))
        border = 2
        inner = np.zeros_like(outside)
        inner[border:h - border, border:w - border] = True
        self.mask = outside & inner & (np.hypot(gx, gy) > 0.5)
        self.gx, self.gy = gx[self.mask], gy[self.mask]
        hessian = np.array([[np.dot(self.gx, self.gx), np.dot(self.gx, self.gy)],
                            [np.dot(self.gx, self.gy), np.dot(self.gy, self.gy)]])
        self.usable = bool(self.mask.sum() > 200 and np.linalg.cond(hessian) < 1e3)
        self._inverse = np.linalg.inv(hessian) if self.usable else np.zeros((2, 2))

    def shift(self, image: np.ndarray) -> np.ndarray:
        """The frame's shift (dx, dy px) against the neutral; zero if the rim cannot be seen well enough."""
        total = np.zeros(2)
        if not self.usable:
            return total
        frame = image.astype(np.float32)
        for _ in range(STEPS):
            # back(x) = frame(x + total): aligned with the neutral when total is the frame's shift
            move = np.array([[1.0, 0.0, -total[0]], [0.0, 1.0, -total[1]]], dtype=np.float32)
            back = cv2.warpAffine(frame, move,
                                  (frame.shape[1], frame.shape[0]), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
            residual = (back - self.neutral)[self.mask]
            step = self._inverse @ np.array([np.dot(self.gx, residual), np.dot(self.gy, residual)])
            total -= step
            if np.abs(step).max() < 1e-3:
                break
        return total


def _spacing(pins: np.ndarray) -> float:
    """Median distance from each pin to its nearest neighbour (px)."""
    d = np.linalg.norm(pins[:, None, :] - pins[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))
