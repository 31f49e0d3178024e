"""Regions of interest and the grid of subset centres inside them."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pcstrain.errors import InputError


def roi_mask(shape: tuple[int, int], rect: tuple[int, int, int, int] | None = None,
             polygon: np.ndarray | None = None, mask: np.ndarray | None = None) -> np.ndarray:
    """Region of interest as a boolean mask.

    Parameters
    ----------
    shape : (int, int)
        (H, W).
    rect : (int, int, int, int), optional
        x0, y0, x1, y1, inclusive.
    polygon : (K, 2) ndarray, optional
        Vertices, px.
    mask : (H, W) ndarray, optional
        A mask image (nonzero inside).

    Returns
    -------
    (H, W) bool ndarray
        The whole image when none is given.

    Raises
    ------
    InputError
        On a reversed, empty or out-of-image ``rect`` or a polygon of fewer than 3 vertices.
    """
    h, w = shape
    if rect is not None:
        x0, y0, x1, y1 = (int(v) for v in rect)
        if x1 <= x0 or y1 <= y0:
            raise InputError(f"`rect` {x0},{y0},{x1},{y1} is reversed or empty: x0,y0 is the top-left corner, "
                             "x1,y1 the bottom-right (x1 > x0, y1 > y0)")
        if not (0 <= x0 < x1 < w and 0 <= y0 < y1 < h):
            raise InputError(f"`rect` {x0},{y0},{x1},{y1} is not inside the {w}x{h} image")
        out = np.zeros((h, w), bool)
        out[y0:y1 + 1, x0:x1 + 1] = True
    else:
        out = np.ones((h, w), bool)
    if polygon is not None:
        poly = np.asarray(polygon, float).reshape(-1, 2)
        if len(poly) < 3:
            raise InputError("ROI polygon needs at least 3 vertices")
        p = np.zeros((h, w), np.uint8)
        cv2.fillPoly(p, [np.round(poly).astype(np.int32)], 1)
        out &= p.astype(bool)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != (h, w):
            raise InputError(f"ROI mask is {m.shape[1]}x{m.shape[0]}, the image is {w}x{h}")
        out &= m > 0
    return out


@dataclass
class Grid:
    """Subset centres (n, 2) integer (x, y) on a regular grid, with their (row, col) grid indices."""

    centres: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int]

    def index_map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point indices over the points' bounding box of the grid, -1 where the grid has no point.

        Returns
        -------
        map : (rows, cols) int64 ndarray
        rows, cols : (n,) int64 ndarray
            Each point's row and column in ``map``.
        """
        if len(self.rows) == 0:
            return np.full((0, 0), -1, np.int64), self.rows, self.cols
        # The bounding box only: the whole grid of a small ROI in a big image would be megabytes.
        rows, cols = self.rows - self.rows.min(), self.cols - self.cols.min()
        m = np.full((rows.max() + 1, cols.max() + 1), -1, np.int64)
        m[rows, cols] = np.arange(len(rows))
        return m, rows.astype(np.int64, copy=False), cols.astype(np.int64, copy=False)


def subset_grid(mask: np.ndarray, subset: int, step: int, margin: int = 3) -> Grid:
    """Grid points whose whole subset lies inside ``mask`` and ``margin`` px inside the image."""
    if subset < 5 or subset % 2 == 0:
        raise InputError(f"`subset` {subset}: must be an odd number >= 5")
    if step < 1:
        raise InputError(f"`step` {step}: must be >= 1")
    h, w = mask.shape
    half = subset // 2
    lo = half + margin
    if w - 1 - lo < lo or h - 1 - lo < lo:
        raise InputError(f"`subset` {subset} does not fit in the {w}x{h} image")
    cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
    if len(cols) and step > max(cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1):
        span = (cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1)
        where = f"the {w}x{h} image" if span == (w, h) else f"the {span[0]}x{span[1]} px region of interest"
        raise InputError(f"`step` {step} is larger than {where}: the grid would hold a single subset")
    xs = np.arange(lo, w - lo, step)
    ys = np.arange(lo, h - lo, step)
    # A subset is usable when no pixel of it is outside the mask: erode the mask by the subset,
    # within the mask's bounding box only (a small ROI in a big image stays small).
    cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
    if len(cols) == 0:
        raise InputError(f"`subset` {subset} is larger than the region of interest: no subset fits inside it")
    x0, x1, y0, y1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    inside = cv2.erode(mask[y0:y1, x0:x1].astype(np.uint8), np.ones((subset, subset), np.uint8),
                       borderValue=0).astype(bool)
    # Only the grid nodes within the bounding box (a small ROI of a big image stays small here too).
    i0, i1 = np.searchsorted(xs, [x0, x1])
    j0, j1 = np.searchsorted(ys, [y0, y1])
    gy, gx = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1), indexing="ij")
    ok = inside[ys[gy] - y0, xs[gx] - x0] if gy.size else np.zeros(gy.shape, bool)
    if not ok.any():
        raise InputError(f"`subset` {subset} is larger than the region of interest: no subset fits inside it")
    rows, cols = gy[ok], gx[ok]
    return Grid(np.column_stack([xs[cols], ys[rows]]).astype(np.int64), rows, cols, (len(ys), len(xs)))
