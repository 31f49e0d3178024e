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
        coef = np.array(image, dtype=np.float64, order="C")
        poles = _POLES[order]
        _prefilter_rows(coef, poles)
        _prefilter_cols(coef, poles)
        return cls(coef, order)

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


@numba.njit(cache=True)
def _gain(poles):
    gain = 1.0
    for z in poles:
        gain *= (1.0 - z) * (1.0 - 1.0 / z)
    return gain


@numba.njit(cache=True)
def _horizon(z, n):
    """Terms of the causal initial sum until z^k is negligible (mirrored signal's sum, truncated)."""
    return min(n, int(np.ceil(np.log(1e-16) / np.log(abs(z)))) + 1)


@numba.njit(parallel=True, cache=True, nogil=True)
def _prefilter_rows(a: np.ndarray, poles: np.ndarray) -> None:
    """In-place recursive B-spline prefilter along each row, mirror boundaries. Rows are filtered a
    few at a time, each step of the recursion taken in all of them at once: one row's recursion is a
    chain of dependent steps, several rows' are independent (half the time; the same arithmetic
    per row)."""
    rows, n = a.shape
    gain = _gain(poles)
    block = 8
    for b in numba.prange((rows + block - 1) // block):
        lo = b * block
        hi = min(rows, lo + block)
        for r in range(lo, hi):
            for k in range(n):
                a[r, k] *= gain
        for z in poles:
            reach = _horizon(z, n)
            for r in range(lo, hi):
                c = a[r]
                zk = z
                s0 = c[0]
                for k in range(1, reach):
                    s0 += zk * c[k]
                    zk *= z
                c[0] = s0
            for k in range(1, n):
                for r in range(lo, hi):
                    a[r, k] += z * a[r, k - 1]
            f = z / (z * z - 1.0)
            for r in range(lo, hi):
                a[r, n - 1] = f * (a[r, n - 1] + z * a[r, n - 2])
            for k in range(n - 2, -1, -1):
                for r in range(lo, hi):
                    a[r, k] = z * (a[r, k + 1] - a[r, k])


@numba.njit(parallel=True, cache=True, nogil=True)
def _prefilter_cols(a: np.ndarray, poles: np.ndarray) -> None:
    """The same along each column, a whole row of columns per step (contiguous, no transpose)."""
    n, cols = a.shape
    gain = _gain(poles)
    block = 256
    for b in numba.prange((cols + block - 1) // block):
        lo = b * block
        hi = min(cols, lo + block)
        for k in range(n):
            for j in range(lo, hi):
                a[k, j] *= gain
        for z in poles:
            zk = z
            for k in range(1, _horizon(z, n)):
                for j in range(lo, hi):
                    a[0, j] += zk * a[k, j]
                zk *= z
            for k in range(1, n):
                for j in range(lo, hi):
                    a[k, j] += z * a[k - 1, j]
            f = z / (z * z - 1.0)
            for j in range(lo, hi):
                a[n - 1, j] = f * (a[n - 1, j] + z * a[n - 2, j])
            for k in range(n - 2, -1, -1):
                for j in range(lo, hi):
                    a[k, j] = z * (a[k + 1, j] - a[k, j])


# Fast-math without the no-NaN assumption: NaN marks samples outside the image.
FAST = {"contract", "arcp", "reassoc", "afn"}


@numba.njit(cache=True, inline="always", fastmath=FAST)
def cubic_weights(t):
    """Cubic B-spline weights for taps i-1 .. i+2 at fraction t, times 6 (a sample is scaled by 1/36
    once rather than each weight)."""
    s = 1.0 - t
    t2 = t * t
    return s * s * s, 3.0 * t2 * t - 6.0 * t2 + 4.0, -3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0, t2 * t


@numba.njit(cache=True, inline="always", fastmath=FAST)
def quintic_weights(t):
    """Quintic B-spline weights for taps i-2 .. i+3 at fraction t (closed form, Horner), times 120 (a
    sample is scaled by 1/14400 once rather than each weight)."""
    s = 1.0 - t
    t2 = t * t
    s2 = s * s
    return (s2 * s2 * s,
            26.0 + t * (-50.0 + t * (20.0 + t * (20.0 + t * (-20.0 + 5.0 * t)))),
            66.0 + t2 * (-60.0 + t2 * (30.0 - 10.0 * t)),
            26.0 + t * (50.0 + t * (20.0 + t * (-20.0 + t * (-20.0 + 10.0 * t)))),
            1.0 + t * (5.0 + t * (10.0 + t * (10.0 + t * (5.0 - 5.0 * t)))),
            t2 * t2 * t)


@numba.njit(cache=True, fastmath=FAST)
def sample_at(coef, order, x, y):
    """The interpolant at (x, y), NaN where a tap would fall outside the coefficients."""
    h, w = coef.shape
    fx = np.floor(x)
    fy = np.floor(y)
    ix = int(fx)
    iy = int(fy)
    t = 1 if order == 3 else 2  # taps reach t before and t + 1 after the sample's pixel
    if x != x or y != y or not (t <= ix < w - t - 1 and t <= iy < h - t - 1):
        return np.nan
    acc = 0.0
    if order == 3:
        a = cubic_weights(x - fx)
        b = cubic_weights(y - fy)
        for j in range(4):
            r = coef[iy - 1 + j]
            acc += b[j] * (a[0] * r[ix - 1] + a[1] * r[ix] + a[2] * r[ix + 1] + a[3] * r[ix + 2])
    else:
        a = quintic_weights(x - fx)
        b = quintic_weights(y - fy)
        for j in range(6):
            r = coef[iy - 2 + j]
            acc += b[j] * (a[0] * r[ix - 2] + a[1] * r[ix - 1] + a[2] * r[ix] + a[3] * r[ix + 1]
                           + a[4] * r[ix + 2] + a[5] * r[ix + 3])
    return acc * (1.0 / 36.0 if order == 3 else 1.0 / 14400.0)


@numba.njit(parallel=True, cache=True)
def _sample_many(coef, order, x, y, out):
    for k in numba.prange(x.size):
        out[k] = sample_at(coef, order, x[k], y[k])
