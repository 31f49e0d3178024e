"""B-spline image interpolation: prefilter once, sample values and gradients many times.

Coefficients come from the recursive prefilter (Unser's poles, mirror boundary, in
numba over rows and columns), so the interpolant passes exactly through the pixel values; gradients are the interpolant's
own derivatives, consistent with the values (what IC-GN needs for unbiased sub-pixel
estimates). Cubic by default, quintic on request.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from pcstrain.errors import InputError

#: Pixels a sample must keep from the border so every tap is a real coefficient.
MARGIN = {3: 2, 5: 3}


@dataclass
class BSplineImage:
    """Prefiltered coefficients of an image (prepare once, sample many)."""

    coef: np.ndarray
    order: int

    @classmethod
    def from_image(cls, image: np.ndarray, order: int = 3) -> "BSplineImage":
        if order not in MARGIN:
            raise InputError(f"interpolation order {order}: choose 3 (cubic) or 5 (quintic)")
        img = np.array(image, dtype=np.float64, order="C")
        poles = _POLES[order]
        _prefilter_rows(img, poles)
        cols = np.ascontiguousarray(img.T)
        _prefilter_rows(cols, poles)
        return cls(np.ascontiguousarray(cols.T), order)

    @property
    def shape(self) -> tuple[int, int]:
        return self.coef.shape

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Interpolated values at (x, y) (NaN outside the usable area)."""
        x = np.ascontiguousarray(x, np.float64).ravel()
        y = np.ascontiguousarray(y, np.float64).ravel()
        out = np.empty(x.size)
        _sample_many(self.coef, self.order, x, y, out)
        return out

    def gradients_at_pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """d/dx and d/dy of the interpolant at every pixel centre."""
        if self.order == 3:
            smooth, deriv = np.array([1, 4, 1]) / 6.0, np.array([-0.5, 0.0, 0.5])
        else:
            smooth = np.array([1, 26, 66, 26, 1]) / 120.0
            deriv = np.array([-1, -10, 0, 10, 1]) / 24.0
        c = self.coef
        # Separable filters; OpenCV's REFLECT_101 border is scipy's "mirror".
        gx = cv2.sepFilter2D(c, cv2.CV_64F, deriv, smooth, borderType=cv2.BORDER_REFLECT_101)
        gy = cv2.sepFilter2D(c, cv2.CV_64F, smooth, deriv, borderType=cv2.BORDER_REFLECT_101)
        return np.ascontiguousarray(gx), np.ascontiguousarray(gy)


#: Poles of the B-spline interpolation prefilters (Unser, 1999).
_POLES = {3: np.array([np.sqrt(3.0) - 2.0]),
          5: np.array([np.sqrt(135.0 / 2.0 - np.sqrt(17745.0 / 4.0)) + np.sqrt(105.0 / 4.0) - 6.5,
                       np.sqrt(135.0 / 2.0 + np.sqrt(17745.0 / 4.0)) - np.sqrt(105.0 / 4.0) - 6.5])}


@numba.njit(parallel=True, cache=True)
def _prefilter_rows(a: np.ndarray, poles: np.ndarray) -> None:
    """In-place recursive B-spline prefilter along each row, mirror boundaries."""
    rows, n = a.shape
    gain = 1.0
    for z in poles:
        gain *= (1.0 - z) * (1.0 - 1.0 / z)
    for r in numba.prange(rows):
        c = a[r]
        for k in range(n):
            c[k] *= gain
        for z in poles:
            # Causal initial value: the mirrored signal's sum, truncated where z^k is negligible.
            horizon = min(n, int(np.ceil(np.log(1e-16) / np.log(abs(z)))) + 1)
            zk = z
            s0 = c[0]
            for k in range(1, horizon):
                s0 += zk * c[k]
                zk *= z
            c[0] = s0
            for k in range(1, n):
                c[k] += z * c[k - 1]
            c[n - 1] = (z / (z * z - 1.0)) * (c[n - 1] + z * c[n - 2])
            for k in range(n - 2, -1, -1):
                c[k] = z * (c[k + 1] - c[k])


@numba.njit(cache=True, inline="always")
def cubic_weights(t: float, w: np.ndarray) -> None:
    s = 1.0 - t
    t2 = t * t
    w[0] = s * s * s / 6.0
    w[1] = (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0
    w[2] = (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0
    w[3] = t2 * t / 6.0


@numba.njit(cache=True, inline="always")
def quintic_weights(t: float, w: np.ndarray) -> None:
    # Quintic B-spline at offsets t+2, t+1, t, t-1, t-2, t-3 (taps i-2 .. i+3).
    for j in range(6):
        x = t + 2.0 - j
        # beta5(x) = 1/120 sum_k (-1)^k C(6,k) (x + 3 - k)_+^5
        acc = 0.0
        c = 1.0
        for k in range(7):
            v = x + 3.0 - k
            if v > 0:
                acc += c * v ** 5
            c = -c * (6 - k) / (k + 1)
        w[j] = acc / 120.0


@numba.njit(cache=True)
def sample_one(coef: np.ndarray, order: int, x: float, y: float, wx: np.ndarray, wy: np.ndarray) -> float:
    """Interpolated value at (x, y); NaN if any tap would fall outside the coefficients."""
    h, w = coef.shape
    ix = int(np.floor(x))
    iy = int(np.floor(y))
    if order == 3:
        lo, taps = 1, 4
        if ix < 1 or iy < 1 or ix + 2 >= w or iy + 2 >= h:
            return np.nan
        cubic_weights(x - ix, wx)
        cubic_weights(y - iy, wy)
    else:
        lo, taps = 2, 6
        if ix < 2 or iy < 2 or ix + 3 >= w or iy + 3 >= h:
            return np.nan
        quintic_weights(x - ix, wx)
        quintic_weights(y - iy, wy)
    acc = 0.0
    for j in range(taps):
        row = iy - lo + j
        r = 0.0
        for i in range(taps):
            r += wx[i] * coef[row, ix - lo + i]
        acc += wy[j] * r
    return acc


@numba.njit(parallel=True, cache=True)
def _sample_many(coef, order, x, y, out):
    for k in numba.prange(x.size):
        wx = np.empty(6)
        wy = np.empty(6)
        out[k] = sample_one(coef, order, x[k], y[k], wx, wy)
