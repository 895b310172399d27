"""Pin detectors: image (uint8 H×W, bright pins on a dark background) → N×2 pin centres (x, y) in px.

Two backends behind one call: ``ComponentsDetector`` (threshold + connected components, intensity-weighted
sub-pixel centroids; the default, faster and more accurate in ``edgetrace.experiments.bench_pins``) and
``BlobDetector`` (cv2.SimpleBlobDetector with ``blobColor=255``, the lab's original choice).
"""

from __future__ import annotations

from typing import Protocol

import cv2
import numpy as np

from edgetrace.services.pins.settings import DetectorSettings

SPLIT_STEPS = 12
MIN_PIECE_PX = 2


class Detector(Protocol):
    def detect(self, image: np.ndarray) -> np.ndarray:
        """Pin centres of ``image`` as an N×2 float64 array (x, y)."""
        ...


class ComponentsDetector:
    """Threshold (Otsu unless fixed), label the bright regions, keep those of plausible area, and take
    each one's centroid weighted by intensity above the threshold (sub-pixel, unbiased for round dots).

    Pins pressed together merge at a global threshold: a region larger than ``split_area`` × the median
    region is thresholded again, higher, until it falls apart into separate pins (or stays one). A region
    larger than ``merge_area`` × the median is more than a few pins pressed together (the rim's bright
    ring, a glare) and is dropped: the centroid of an arc of the rim lies among the pins. One smaller than
    ``min_area_share`` × the median is a speck (camera noise on the rim's ring breaks it into dozens) and
    is dropped too: every pin's dot is about the same size."""

    def __init__(self, settings: DetectorSettings | None = None) -> None:
        self.settings = settings or DetectorSettings()
        size = self.settings.background_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if size > 0 else None
        self.pin_area: float | None = None
        """A pin's dot area (px) measured on the neutral frame (``calibrate``); until then each frame's
        median region stands for it."""

    def _regions(self, image: np.ndarray) -> tuple[np.ndarray, float, int, np.ndarray, np.ndarray]:
        """The image the regions come from, its threshold, and the labelled regions (count, labels, stats)."""
        img = image if self._kernel is None else cv2.morphologyEx(image, cv2.MORPH_TOPHAT, self._kernel)
        mode = cv2.THRESH_BINARY | (cv2.THRESH_OTSU if self.settings.threshold == 0 else 0)
        thr, binary = cv2.threshold(img, self.settings.threshold, 255, mode)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8, ltype=cv2.CV_32S)
        return img, float(thr), int(count), labels, stats

    def calibrate(self, image: np.ndarray, pins: np.ndarray) -> None:
        """Measure a pin's dot area on the neutral frame ``image`` whose pins (P×2) are known: a tap's frame
        may show more specks (a noisy rim) than pins, and its median region would be a speck."""
        _, _, _, labels, stats = self._regions(image)
        h, w = labels.shape
        xs = np.clip(np.rint(pins[:, 0]).astype(int), 0, w - 1)
        ys = np.clip(np.rint(pins[:, 1]).astype(int), 0, h - 1)
        own = labels[ys, xs]
        own = own[own > 0]
        if len(own):
            self.pin_area = float(np.median(stats[own, cv2.CC_STAT_AREA]))

    def detect(self, image: np.ndarray) -> np.ndarray:
        img, thr, count, labels, stats = self._regions(image)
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
        if not keep.any():
            return np.empty((0, 2))
        typical = self.pin_area or float(np.median(area[keep]))
        keep &= area <= self.settings.merge_area * typical  # the rim's ring or a glare: not pins
        keep &= area >= self.settings.min_area_share * typical  # a speck of noise or of the rim
        merged = keep & (area > self.settings.split_area * typical)
        keep &= ~merged
        centres = [np.column_stack([cx[keep] / total[keep], cy[keep] / total[keep]])]
        for label in np.flatnonzero(merged):
            centres.append(self._split(img, labels, stats[label], int(label), float(thr)))
        return np.concatenate(centres)

    def _split(self, img: np.ndarray, labels: np.ndarray, stat: np.ndarray, label: int,
               thr: float) -> np.ndarray:
        """Centres of the pins in one merged region: the lowest higher threshold that separates them."""
        x, y, w, h = (int(v) for v in stat[:4])
        roi = np.where(labels[y:y + h, x:x + w] == label, img[y:y + h, x:x + w], 0).astype(np.float64)
        top = float(roi.max())
        best = None
        for level in np.linspace(thr, top, SPLIT_STEPS + 2)[1:-1]:
            count, lab = cv2.connectedComponents((roi > level).astype(np.uint8), connectivity=8)
            if np.count_nonzero(np.bincount(lab.ravel())[1:] >= MIN_PIECE_PX) > 1:
                best = (level, count, lab)
                break
        if best is None:
            best = (thr, 2, (roi > thr).astype(np.int32))
        level, count, lab = best
        weight = np.clip(roi - level, 0.0, None)
        ys, xs = np.mgrid[0:h, 0:w]
        out = []
        for k in range(1, count):
            wk = np.where(lab == k, weight, 0.0)
            s = wk.sum()
            if s > 0 and np.count_nonzero(lab == k) >= self.settings.min_area:
                out.append(((wk * xs).sum() / s + x, (wk * ys).sum() / s + y))
        return np.array(out, dtype=np.float64).reshape(-1, 2)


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
