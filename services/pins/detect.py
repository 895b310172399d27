"""Pin detectors: image (uint8 H×W, bright pins on a dark background) → N×2 pin centres (x, y) in px.

Two backends behind one call: ``ComponentsDetector`` (threshold + connected components, intensity-weighted
sub-pixel centroids; the default, faster and more accurate in ``services.pins.bench``) and
``BlobDetector`` (cv2.SimpleBlobDetector with ``blobColor=255``, the lab's original choice).
"""

from __future__ import annotations

from typing import Protocol

import cv2
import numpy as np

from services.pins.settings import DetectorSettings


class Detector(Protocol):
    def detect(self, image: np.ndarray) -> np.ndarray:
        """Pin centres of ``image`` as an N×2 float64 array (x, y)."""
        ...


class ComponentsDetector:
    """Threshold (Otsu unless fixed), label the bright regions, keep those of plausible area, and take
    each one's centroid weighted by intensity above the threshold (sub-pixel, unbiased for round dots)."""

    def __init__(self, settings: DetectorSettings | None = None) -> None:
        self.settings = settings or DetectorSettings()
        size = self.settings.background_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if size > 0 else None

    def detect(self, image: np.ndarray) -> np.ndarray:
        img = image if self._kernel is None else cv2.morphologyEx(image, cv2.MORPH_TOPHAT, self._kernel)
        mode = cv2.THRESH_BINARY | (cv2.THRESH_OTSU if self.settings.threshold == 0 else 0)
        thr, binary = cv2.threshold(img, self.settings.threshold, 255, mode)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8, ltype=cv2.CV_32S)
        if count <= 1:
            return np.empty((0, 2))
        flat = labels.ravel()
        idx = np.flatnonzero(flat)
        lab = flat[idx]
        weight = img.ravel()[idx].astype(np.float64) - float(thr)
        ys, xs = np.divmod(idx, img.shape[1])
        total = np.bincount(lab, weight, minlength=count)
        cx = np.bincount(lab, weight * xs, minlength=count)
        cy = np.bincount(lab, weight * ys, minlength=count)
        area = stats[:, cv2.CC_STAT_AREA]
        keep = (area >= self.settings.min_area) & (area <= self.settings.max_area) & (total > 0)
        keep[0] = False
        return np.column_stack([cx[keep] / total[keep], cy[keep] / total[keep]])


class BlobDetector:
    """cv2.SimpleBlobDetector looking for bright blobs (``blobColor=255``; the default finds dark ones)."""

    def __init__(self, settings: DetectorSettings | None = None) -> None:
        s = self.settings = settings or DetectorSettings()
        params = cv2.SimpleBlobDetector.Params()
        params.blobColor = 255
        params.filterByColor = True
        params.minThreshold, params.maxThreshold = s.blob_min_threshold, s.blob_max_threshold
        params.thresholdStep = s.blob_threshold_step
        params.filterByArea, params.minArea, params.maxArea = True, s.blob_min_area, s.blob_max_area
        params.filterByCircularity, params.minCircularity = True, s.blob_min_circularity
        params.filterByConvexity, params.minConvexity = True, s.blob_min_convexity
        params.filterByInertia, params.minInertiaRatio = True, s.blob_min_inertia
        self._detector = cv2.SimpleBlobDetector.create(params)

    def detect(self, image: np.ndarray) -> np.ndarray:
        points = self._detector.detect(image)
        return np.array([p.pt for p in points], dtype=np.float64).reshape(-1, 2)


DETECTORS: dict[str, type[ComponentsDetector] | type[BlobDetector]] = {
    "components": ComponentsDetector,
    "blob": BlobDetector,
}


def make_detector(settings: DetectorSettings | None = None) -> Detector:
    """The detector ``settings.detector`` names (settings already checked the name)."""
    settings = settings or DetectorSettings()
    return DETECTORS[settings.detector](settings)
