"""Image preprocessing before correlation."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter, maximum_filter, minimum_filter, uniform_filter

from pcstrain.errors import InputError


def local_contrast(image: np.ndarray, window: int = 31) -> np.ndarray:
    """Rescale each pixel by the local min and max over a window (the tyre paper's section 2.4).

    Uneven lighting and reflectivity become a uniform 0..1 range; the min/max maps are
    smoothed over the same window so the rescaling itself adds no texture.
    """
    if window < 3:
        raise InputError(f"contrast window must be >= 3 px, got {window}")
    img = np.asarray(image, float)
    lo = uniform_filter(minimum_filter(img, window), window)
    hi = uniform_filter(maximum_filter(img, window), window)
    span = np.maximum(hi - lo, 1e-6 * max(float(img.max() - img.min()), 1.0))
    return np.clip((img - lo) / span, -0.5, 1.5)


def prefilter(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass (sigma in px); reduces interpolation bias at a small cost in noise."""
    return gaussian_filter(np.asarray(image, float), sigma) if sigma > 0 else np.asarray(image, float)
