"""The simulated TacTip's mechanics: where its pin tips (127 on the paper's 6-ring tip; any hexagonal count)
go when the dome presses on a stimulus.

Sensor frame: origin at the dome's apex, z up (towards the internal camera), x/y turned by the
sensor angle θ relative to the work frame. One tap, physically:

1. the stimulus's surface under the dome is probed once by vertical PyBullet ray casts on a grid;
2. for each frame, the penetration of the surface into the (undeformed) dome at that frame's height;
3. a compliant stimulus takes its share of the indentation (springs in series) and its dragged-down
   surface softens the contact's outline, so the skin sees less and softer indentation;
4. the skin (a membrane under tension) spreads the indentation: deflection = Gaussian of penetration;
5. each pin is a stalk normal to the skin; its tip rises with the skin and tilts with the skin's local
   slope (lateral motion = stalk length × sin(tilt): why TacTip pins amplify edges), and the gel squeezed
   out of the contact pushes the tips away from it.

Magnitudes are a real TacTip's: the tilt saturates (the gel round each stalk resists it) and the gel's
push is bounded (it is confined by the skin), so pins move at most about half their spacing and neighbours
never pass through each other (the skin is continuous).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from edgetrace.sim.world import World


@dataclasses.dataclass(frozen=True)
class Mechanics:
    """Dimensions (mm) of the dome, pins and skin model; ``rings`` hex rings give 1 + 3 r (r + 1) pins."""

    radius_mm: float = 20.0
    rings: int = 6
    max_polar_deg: float = 80.0
    stalk_mm: float = 3.0
    membrane_sigma_mm: float = 1.5
    gel_push_mm: float = 5.0
    gel_sigma_mm: float = 2.0  # the squeezed gel moves the skin next to the contact, not across the dome
    max_tilt_deg: float = 25.0  # stalks held in gel tilt ~25° at most however steep the skin gets
    gel_max_mm: float = 0.5  # the skin-confined gel shifts tips sideways by well under a pin spacing (~4 mm)
    object_sigma_mm: float = 3.0
    grid_mm: float = 0.5
    coupling_mm: float = 0.0  # stalks tilt with the skin's slope averaged over at least this (see _coupled)


def hex_rings(rings: int) -> np.ndarray:
    """Hexagonal lattice points ring by ring: centre, then 6k points of ring k anticlockwise from +x."""
    pts = [np.zeros(2)]
    corners = np.array([[math.cos(math.pi / 3 * j), math.sin(math.pi / 3 * j)] for j in range(7)])
    for k in range(1, rings + 1):
        for j in range(6):
            a, b = corners[j] * k, corners[j + 1] * k
            for s in range(k):
                pts.append(a + (b - a) * s / k)
    return np.array(pts)


def blur(fields: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Gaussian blur of each F × n × n field (zero outside the grid; all-zero fields are skipped)."""
    out = np.zeros_like(fields)
    for i, field in enumerate(fields):
        if field.any():
            out[i] = cv2.GaussianBlur(field, (0, 0), sigma_cells, borderType=cv2.BORDER_CONSTANT)
    return out


class TacTip:
    """Pin geometry of the dome and the mechanics that move the pin tips during a press."""

    def __init__(self, mech: Mechanics | None = None) -> None:
        self.mech = m = mech or Mechanics()
        self.skin = self.skin_points(m)
        self.tips_rest = self.rest_tips(m)
        r = m.radius_mm
        # membrane grid (sensor frame), big enough for every pin plus the spreading kernels
        half = r * math.sin(math.radians(m.max_polar_deg)) + 3 * m.membrane_sigma_mm
        self.n_grid = n = 2 * math.ceil(half / m.grid_mm) + 1
        axis = (np.arange(n) - n // 2) * m.grid_mm
        gx, gy = np.meshgrid(axis, axis)
        self.grid_xy = np.c_[gx.ravel(), gy.ravel()]
        rr = np.hypot(gx, gy).ravel()
        self.grid_r = rr
        self.dome_rise = np.where(rr < r, r - np.sqrt(np.clip(r**2 - rr**2, 0, None)), np.inf)
        self._bilinear(self.tips_rest[:, :2], axis)

    @staticmethod
    def skin_points(m: Mechanics) -> np.ndarray:
        """Where each pin's stalk meets the dome's skin (P × 3, sensor frame): the lattice over the dome."""
        lattice = hex_rings(m.rings)
        polar = np.hypot(lattice[:, 0], lattice[:, 1]) / m.rings * math.radians(m.max_polar_deg)
        azimuth = np.arctan2(lattice[:, 1], lattice[:, 0])
        r = m.radius_mm
        return np.c_[
            r * np.sin(polar) * np.cos(azimuth), r * np.sin(polar) * np.sin(azimuth), r * (1 - np.cos(polar))
        ]

    @classmethod
    def rest_tips(cls, m: Mechanics) -> np.ndarray:
        """Pin tips at rest (P × 3): a stalk's length in from the skin, towards the dome's centre."""
        skin = cls.skin_points(m)
        centre = np.array([0.0, 0.0, m.radius_mm])
        return skin + m.stalk_mm * (centre - skin) / m.radius_mm

    @property
    def pins(self) -> int:
        return len(self.tips_rest)

    def _bilinear(self, xy: np.ndarray, axis: np.ndarray) -> None:
        """Precompute bilinear interpolation of grid fields at the pins' rest positions."""
        g = self.mech.grid_mm
        fx = (xy[:, 0] - axis[0]) / g
        fy = (xy[:, 1] - axis[0]) / g
        ix, iy = np.floor(fx).astype(int), np.floor(fy).astype(int)
        tx, ty = fx - ix, fy - iy
        n = self.n_grid
        self._idx = np.stack([iy * n + ix, iy * n + ix + 1, (iy + 1) * n + ix, (iy + 1) * n + ix + 1])
        self._w = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty])

    def _at_pins(self, field: np.ndarray) -> np.ndarray:
        """Field (F × n × n) sampled at the pins (F × P)."""
        flat = field.reshape(field.shape[0], -1)
        return np.einsum("fkp,kp->fp", flat[:, self._idx], self._w)

    def penetration(self, world: World, pose_xy: np.ndarray, theta: float, apex_z: np.ndarray) -> np.ndarray:
        """Depth (mm, F × n × n) by which the stimulus enters the undeformed dome in each frame."""
        m = self.mech
        n = self.n_grid
        out = np.zeros((len(apex_z), n * n))
        lowest = float(np.min(apex_z))
        reach = world.top_max_mm - lowest
        if world.stimulus is None or reach <= 0:
            return out.reshape(-1, n, n)
        r = m.radius_mm
        r_contact = r if reach >= r else math.sqrt(r**2 - (r - reach) ** 2)
        cells = np.flatnonzero(self.grid_r <= r_contact + m.grid_mm)
        c, s = math.cos(theta), math.sin(theta)
        local = self.grid_xy[cells]
        work = pose_xy + local @ np.array([[c, s], [-s, c]])
        surface = world.surface_mm(work, lowest - 0.01)
        dome = apex_z[:, None] + self.dome_rise[cells][None, :]
        out[:, cells] = np.clip(surface[None, :] - dome, 0.0, None)
        return out.reshape(-1, n, n)

    def skin_deflection(self, pen: np.ndarray, compliance: float) -> np.ndarray:
        """Membrane deflection (mm, F × n × n) from the penetration, after the stimulus takes its share.

        A compliant stimulus and the skin are springs in series: the skin takes ``1 - compliance`` of the
        indentation, and the soft surface, dragged down around the contact, softens its outline."""
        g = self.mech.grid_mm
        if compliance > 0:
            pen = (1.0 - compliance) * blur(pen, compliance * self.mech.object_sigma_mm / g)
        return blur(pen, self.mech.membrane_sigma_mm / g)

    def _coupled(self, defl: np.ndarray) -> np.ndarray:
        """The deflection whose slope tilts the stalks: the gel couples neighbouring stalks, so they tilt
        with the skin's slope averaged over at least ``coupling_mm`` (the paper tip's membrane spread per
        pin spacing); a skin that spreads less than that would make neighbours cross."""
        m = self.mech
        extra = m.coupling_mm**2 - m.membrane_sigma_mm**2
        return defl if extra <= 1e-12 else blur(defl, math.sqrt(extra) / m.grid_mm)

    def pin_tips(self, pen: np.ndarray, compliance: float) -> np.ndarray:
        """Pin tip positions (F × P × 3, sensor frame) for the given penetration fields."""
        m = self.mech
        g = m.grid_mm
        defl = self.skin_deflection(pen, compliance)
        dy, dx = np.gradient(self._coupled(defl), g, axis=(1, 2))
        gel_sig = m.gel_sigma_mm / g
        squeeze = blur(pen, gel_sig)
        sy, sx = np.gradient(squeeze, g, axis=(1, 2))
        w = self._at_pins(defl)
        wx, wy = self._at_pins(dx), self._at_pins(dy)
        qx, qy = self._at_pins(sx), self._at_pins(sy)
        # the gel round each stalk resists its tilting: the tip follows a gentle slope, then saturates
        max_tilt = math.radians(m.max_tilt_deg)
        slope = np.hypot(wx, wy)
        angle = np.arctan(slope)
        tilt = angle / (1.0 + (angle / max_tilt) ** 4) ** 0.25
        swing = m.stalk_mm * np.sin(tilt) / np.maximum(slope, 1e-12)
        # the gel is confined by the skin: what the contact squeezes sideways is bounded by its volume
        px, py = m.gel_push_mm * qx, m.gel_push_mm * qy
        bound = 1.0 / np.sqrt(1.0 + (px**2 + py**2) / m.gel_max_mm**2)
        tips = np.broadcast_to(self.tips_rest, (pen.shape[0], self.pins, 3)).copy()
        tips[..., 0] += -swing * wx - px * bound
        tips[..., 1] += -swing * wy - py * bound
        tips[..., 2] += w + m.stalk_mm * (1.0 - np.cos(tilt))
        return tips
