"""Image preprocessing before correlation."""
from __future__ import annotations

import numpy as np
from pcstrain.errors import InputError


def local_contrast(image: np.ndarray, window: int = 31) -> np.ndarray:
    """Rescale each pixel by the local min and max over a window (the tyre paper's section 2.4).

    Uneven lighting and reflectivity become a uniform 0..1 range; the min/max maps are
    smoothed over the same window so the rescaling itself adds no texture.
    """
    from scipy.ndimage import maximum_filter, minimum_filter, uniform_filter

    if window < 3:
        raise InputError(f"contrast window must be >= 3 px, got {window}")
    img = np.asarray(image, float)
    lo = uniform_filter(minimum_filter(img, window), window)
    hi = uniform_filter(maximum_filter(img, window), window)
    # A floor relative to the image's own range (any intensity scale), tiny for a blank image.
    span = np.maximum(hi - lo, max(1e-6 * float(np.ptp(img)), np.finfo(float).tiny))
    return np.clip((img - lo) / span, -0.5, 1.5)


def prefilter(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass (sigma in px); reduces interpolation bias at a small cost in noise."""
    if sigma <= 0:
        return np.asarray(image, float)
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(np.asarray(image, float), sigma)
