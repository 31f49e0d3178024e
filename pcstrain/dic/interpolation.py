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


# Fast-math without the no-NaN assumption: NaN marks samples outside the image.
FAST = {"contract", "arcp", "reassoc", "afn"}


@numba.njit(cache=True, inline="always", fastmath=FAST)
def cubic_weights(t):
    # Cubic B-spline weights for taps i-1 .. i+2 at fraction t.
    s = 1.0 - t
    t2 = t * t
    return (s * s * s / 6.0, (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0, (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
            t2 * t / 6.0)


@numba.njit(cache=True, inline="always", fastmath=FAST)
def sample3(coef, x, y):
    h, w = coef.shape
    ix = int(np.floor(x))
    iy = int(np.floor(y))
    if ix < 1 or iy < 1 or ix + 2 >= w or iy + 2 >= h:
        return np.nan
    a0, a1, a2, a3 = cubic_weights(x - ix)
    b0, b1, b2, b3 = cubic_weights(y - iy)
    acc = 0.0
    r = coef[iy - 1]
    acc += b0 * (a0 * r[ix - 1] + a1 * r[ix] + a2 * r[ix + 1] + a3 * r[ix + 2])
    r = coef[iy]
    acc += b1 * (a0 * r[ix - 1] + a1 * r[ix] + a2 * r[ix + 1] + a3 * r[ix + 2])
    r = coef[iy + 1]
    acc += b2 * (a0 * r[ix - 1] + a1 * r[ix] + a2 * r[ix + 1] + a3 * r[ix + 2])
    r = coef[iy + 2]
    acc += b3 * (a0 * r[ix - 1] + a1 * r[ix] + a2 * r[ix + 1] + a3 * r[ix + 2])
    return acc


@numba.njit(cache=True, inline="always", fastmath=FAST)
def quintic_weights(t, w):
    # Quintic B-spline weights for taps i-2 .. i+3 at fraction t (closed form).
    s = 1.0 - t
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    t5 = t4 * t
    w[0] = s ** 5 / 120.0
    w[1] = (26.0 - 50.0 * t + 20.0 * t2 + 20.0 * t3 - 20.0 * t4 + 5.0 * t5) / 120.0
    w[2] = (66.0 - 60.0 * t2 + 30.0 * t4 - 10.0 * t5) / 120.0
    w[3] = (26.0 + 50.0 * t + 20.0 * t2 - 20.0 * t3 - 20.0 * t4 + 10.0 * t5) / 120.0
    w[4] = (1.0 + 5.0 * t + 10.0 * t2 + 10.0 * t3 + 5.0 * t4 - 5.0 * t5) / 120.0
    w[5] = t5 / 120.0


@numba.njit(cache=True, inline="always", fastmath=FAST)
def sample5(coef, x, y, wx, wy):
    h, w = coef.shape
    ix = int(np.floor(x))
    iy = int(np.floor(y))
    if ix < 2 or iy < 2 or ix + 3 >= w or iy + 3 >= h:
        return np.nan
    quintic_weights(x - ix, wx)
    quintic_weights(y - iy, wy)
    acc = 0.0
    for j in range(6):
        r = coef[iy - 2 + j]
        acc += wy[j] * (wx[0] * r[ix - 2] + wx[1] * r[ix - 1] + wx[2] * r[ix] + wx[3] * r[ix + 1]
                        + wx[4] * r[ix + 2] + wx[5] * r[ix + 3])
    return acc


@numba.njit(cache=True, inline="always")
def sample(coef, order, x, y, wx, wy):
    if order == 3:
        return sample3(coef, x, y)
    return sample5(coef, x, y, wx, wy)


@numba.njit(parallel=True, cache=True)
def _sample_many(coef, order, x, y, out):
    for k in numba.prange(x.size):
        wx = np.empty(6)
        wy = np.empty(6)
        out[k] = sample(coef, order, x[k], y[k], wx, wy)
