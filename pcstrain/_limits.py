"""Limits relative to a field's own typical value, each with an absolute floor.

A limit scaled by a statistic of the data collapses on exact data (an image matched with itself, a
frame identical to frame 0): the field's median residual, deficit or sigma is then rounding, and any
multiple of it flags every point. So every such limit has a floor with a physical meaning.
"""
from __future__ import annotations

import numpy as np


def relative_limit(values: np.ndarray, factor: float, floor: float) -> float:
    """``factor`` times the median of the finite ``values``, and at least ``floor`` (``floor`` when
    none is finite).

    Parameters
    ----------
    values : ndarray
        The field's residuals (or deficits, sigmas) over its valid points.
    factor : float
    floor : float
        In the units of ``values``.

    Returns
    -------
    float
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return max(factor * float(np.median(v)), floor) if v.size else floor
