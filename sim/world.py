"""The PyBullet world (DIRECT mode): a table and one static stimulus, probed by vertical ray casts.

The stimulus is a PyBullet heightfield built from its outline and top shape: vertices 0.5 mm apart,
the edge a ramp one cell wide centred on the true outline (so a point's height varies continuously
as the sensor moves; there are no sliver triangles), the table a plane at z = -height_mm. PyBullet
failures are raised as HardwareError.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pybullet
from matplotlib.path import Path as PolyPath
from scipy.spatial import cKDTree

from edgetrace.shared.errors import HardwareError
from edgetrace.sim.stimuli import Stimulus

log = logging.getLogger(__name__)

MISS = -1.0e9  # height reported where a ray hits nothing


@contextmanager
def _bullet(what: str) -> Iterator[None]:
    """Translate pybullet's errors into HardwareError at this boundary."""
    try:
        yield
    except pybullet.error as exc:
        raise HardwareError(f"pybullet failed to {what}: {exc}") from exc


def _resample(outline: np.ndarray, step_mm: float) -> np.ndarray:
    """Points along the closed outline no more than ``step_mm`` apart."""
    a = outline
    b = np.roll(outline, -1, axis=0)
    counts = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / step_mm).astype(int))
    parts = [a[i] + (b[i] - a[i]) * (np.arange(c)[:, None] / c) for i, c in enumerate(counts)]
    return np.vstack(parts)


def heightfield(stimulus: Stimulus, cell_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex x (nc), y (nr) coordinates and heights (nr × nc) of the stimulus's heightfield, in mm."""
    margin = stimulus.rounding_extent_mm + 3 * cell_mm + 1.0
    lo = stimulus.outline_mm.min(axis=0) - margin
    hi = stimulus.outline_mm.max(axis=0) + margin
    nc, nr = (np.ceil((hi - lo) / cell_mm).astype(int) + 1).tolist()
    xs = lo[0] + cell_mm * np.arange(nc)
    ys = lo[1] + cell_mm * np.arange(nr)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.c_[gx.ravel(), gy.ravel()]
    dense = _resample(stimulus.outline_mm, min(0.1, cell_mm / 4))
    dist, _ = cKDTree(dense).query(pts)
    inside = PolyPath(stimulus.outline_mm).contains_points(pts)
    signed = np.where(inside, dist, -dist)
    table = -stimulus.height_mm
    top = stimulus.top_mm(pts, np.clip(signed, 0.0, None))
    ramp = np.clip(0.5 + signed / cell_mm, 0.0, 1.0)
    heights = table + (top - table) * ramp
    return xs, ys, np.clip(heights, table, None).reshape(nr, nc)


class World:
    """A PyBullet DIRECT world holding at most one stimulus (None = empty: no table, nothing to touch)."""

    def __init__(self, stimulus: Stimulus | None, *, cell_mm: float = 0.5) -> None:
        self.stimulus = stimulus
        self.cell_mm = cell_mm
        with _bullet("connect in DIRECT mode"):
            self.client = pybullet.connect(pybullet.DIRECT)
        if self.client < 0:
            raise HardwareError("pybullet could not start a DIRECT physics server")
        self.top_max_mm = 0.0
        try:
            if stimulus is not None:
                self._add_stimulus(stimulus)
        except BaseException:
            self.close()
            raise

    def _add_stimulus(self, stimulus: Stimulus) -> None:
        xs, ys, heights = heightfield(stimulus, self.cell_mm)
        hmin, hmax = float(heights.min()), float(heights.max())
        self.top_max_mm = hmax
        nr, nc = heights.shape
        cid = self.client
        with _bullet(f"build the heightfield of {stimulus.name}"):
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_HEIGHTFIELD,
                meshScale=[self.cell_mm, self.cell_mm, 1.0],
                heightfieldData=heights.ravel().tolist(),
                numHeightfieldRows=nc,
                numHeightfieldColumns=nr,
                physicsClientId=cid,
            )
            # bullet centres the heightfield on its base: mid-height, mid-grid
            centre = [float(xs[0] + xs[-1]) / 2, float(ys[0] + ys[-1]) / 2, (hmin + hmax) / 2]
            pybullet.createMultiBody(0, shape, basePosition=centre, physicsClientId=cid)
            plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=cid)
            pybullet.createMultiBody(0, plane, basePosition=[0, 0, -stimulus.height_mm], physicsClientId=cid)
        log.debug("world: %s heightfield %d×%d at %.2f mm", stimulus.name, nc, nr, self.cell_mm)

    def surface_mm(self, xy: np.ndarray, z_low_mm: float) -> np.ndarray:
        """Height of the top surface at work points ``xy`` (K×2); MISS where none is above ``z_low_mm``."""
        out = np.full(len(xy), MISS)
        if self.stimulus is None or len(xy) == 0:
            return out
        z_high = self.top_max_mm + 1.0
        start = np.c_[xy, np.full(len(xy), z_high)]
        end = np.c_[xy, np.full(len(xy), z_low_mm)]
        with _bullet("cast rays"):
            hits = pybullet.rayTestBatch(
                start.tolist(), end.tolist(), numThreads=1, physicsClientId=self.client
            )
        frac = np.array([h[2] if h[0] >= 0 else np.nan for h in hits])
        ok = np.isfinite(frac)
        out[ok] = z_high + frac[ok] * (z_low_mm - z_high)
        return out

    def close(self) -> None:
        """Disconnect the physics server (idempotent)."""
        if getattr(self, "client", -1) >= 0:
            try:
                pybullet.disconnect(physicsClientId=self.client)
            except pybullet.error:
                log.debug("pybullet disconnect failed", exc_info=True)
            self.client = -1
