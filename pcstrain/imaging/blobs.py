"""Dark dots on a bright background: binary blobs and sub-pixel centroids.

Blobs come from an Otsu threshold and connected components; each centroid is then
the darkness-weighted mean over the blob's padded bounding box, which uses the
grey levels of the edge pixels and so is far more precise than the binary centroid.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Blobs:
    """Detected dots: centroids (N, 2) in pixels (x, y), areas (N,) in pixels."""

    centroids: np.ndarray
    areas: np.ndarray


def detect_dots(image: np.ndarray, min_area: float = 6.0, max_area: float | None = None,
                max_aspect: float = 4.0) -> Blobs:
    """Find dark dots in a grey image.

    Parameters
    ----------
    min_area, max_area : float
        Accepted blob areas in pixels (``max_area`` defaults to 1 % of the image).
    max_aspect : float
        Blobs whose bounding box is more elongated than this are rejected (edges, wrinkles).
    """
    img = np.asarray(image, np.float64)
    lo, hi = np.percentile(img, [0.5, 99.5])
    u8 = np.clip((img - lo) * (255.0 / max(hi - lo, 1e-9)), 0, 255).astype(np.uint8)
    _, binary = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    max_area = img.size * 0.01 if max_area is None else max_area
    h, w = img.shape
    cents, areas = [], []
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if not min_area <= area <= max_area or max(bw, bh) > max_aspect * min(bw, bh):
            continue
        pad = 2
        x0, y0, x1, y1 = x - pad, y - pad, x + bw + pad, y + bh + pad
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            continue  # touching the border: the centroid would be biased
        patch = img[y0:y1, x0:x1]
        mine = labels[y0:y1, x0:x1] == k
        grown = cv2.dilate(mine.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=pad).astype(bool)
        border = np.concatenate([patch[0], patch[-1], patch[:, 0], patch[:, -1]])
        white = np.median(border)
        wgt = np.where(grown, np.clip(white - patch, 0, None), 0.0)
        total = wgt.sum()
        if total <= 0:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        cents.append(((wgt * xx).sum() / total, (wgt * yy).sum() / total))
        areas.append(float(area))
    return Blobs(np.asarray(cents, float).reshape(-1, 2), np.asarray(areas, float))
