"""Moving averages over frames or along sections, and the precision they buy."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import uniform_filter1d

from pcstrain.errors import InputError

if TYPE_CHECKING:
    from pcstrain.points import PointSeries


def moving_average(values: np.ndarray, n: int, axis: int = 0) -> np.ndarray:
    """Centred N-point moving average; NaNs are skipped and the ends average what is there.

    A sample whose window holds no finite value stays NaN.
    """
    if n < 1:
        raise InputError(f"moving average: window must be >= 1, got {n}")
    v = np.asarray(values, float)
    finite = np.isfinite(v)
    total = uniform_filter1d(np.where(finite, v, 0.0), n, axis=axis, mode="constant", cval=0.0)
    count = uniform_filter1d(finite.astype(float), n, axis=axis, mode="constant", cval=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / count
    out[count < 0.5 / n] = np.nan
    return out


def noise_level(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Noise standard deviation of a smooth signal from its second differences: std(d2) / sqrt(6).

    For white noise on a locally linear trend, the second difference has variance 6 sigma^2.
    """
    d2 = np.diff(np.asarray(values, float), n=2, axis=axis)
    return np.sqrt(np.nanmean(d2 ** 2, axis=axis) / 6.0)


def averaged_precision(noise: np.ndarray | float, n: int) -> np.ndarray:
    """Standard deviation left after an N-point moving average of white noise: sigma / sqrt(N)."""
    return np.asarray(noise, float) / np.sqrt(n)


def smooth_frames(values: np.ndarray, n: int) -> np.ndarray:
    """Centred N-frame moving average along axis 0 of a per-frame series (F, ...), N odd.

    Near the ends the window shrinks symmetrically so it stays centred: a linear trend is
    kept exactly at every frame and frame 0 (the reference) stays itself, so a loading
    series is never measured from a reference mixed with loaded frames. Samples lost in
    the window are skipped, and a sample lost in its own frame stays NaN: smoothing
    never fills in a lost point.

    Raises
    ------
    InputError
        If ``n`` is not a positive odd number.
    """
    if n < 1 or n % 2 == 0:
        raise InputError(f"`n` {n}: the window must be an odd number of frames (a centred average)")
    v = np.asarray(values, float)
    finite = np.isfinite(v)
    zero = np.zeros((1,) + v.shape[1:])
    total = np.concatenate([zero, np.cumsum(np.where(finite, v, 0.0), axis=0)])
    count = np.concatenate([zero, np.cumsum(finite, axis=0)])
    F = len(v)
    k = np.arange(F)
    half = np.minimum(np.minimum(k, F - 1 - k), n // 2)
    lo, hi = k - half, k + half + 1
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (total[hi] - total[lo]) / (count[hi] - count[lo])
    out[~finite] = np.nan
    return out


def smooth_series(series: "PointSeries", n: int) -> "PointSeries":
    """A point series with every point's position averaged over N frames (the triaxial paper uses 5).

    Parameters
    ----------
    series : PointSeries
    n : int
        Window in frames, odd; centred, shrinking symmetrically at the ends (see :func:`smooth_frames`).

    Returns
    -------
    PointSeries with the same ids, validity and quality.

    Raises
    ------
    InputError
        If ``n`` is not a positive odd number.
    """
    from pcstrain.points import PointSeries

    return PointSeries.from_arrays(smooth_frames(series.positions, n), series.ids, series.valid, series.quality)
