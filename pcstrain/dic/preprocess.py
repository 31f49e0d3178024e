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


def gaussian_kernel(sigma: float) -> np.ndarray:
    """The prefilter's 1-D weights: a sampled Gaussian truncated at 4 sigma, summing to one
    (scipy.ndimage.gaussian_filter's default kernel)."""
    r = int(4 * sigma + 0.5)
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return k / k.sum()


def prefilter(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass (sigma in px); reduces interpolation bias at a small cost in noise.

    The separable pass is OpenCV's (5x less CPU than scipy.ndimage at 1 MP); its REFLECT border
    is scipy's "reflect", so results are scipy's gaussian_filter to rounding (1e-13 grey levels).
    """
    if sigma <= 0:
        return np.asarray(image, float)
    import cv2

    k = gaussian_kernel(sigma)
    return cv2.sepFilter2D(np.ascontiguousarray(image, dtype=np.float64), cv2.CV_64F, k, k,
                           borderType=cv2.BORDER_REFLECT)
