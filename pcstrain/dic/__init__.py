"""2-D subset DIC: images in, correspondences out. Knows nothing of cameras or 3-D."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "DICSettings": "engine", "Reference": "engine", "correlate": "engine", "find_targets": "ptv",
    "track_targets": "ptv", "track_series": "tracking", "roi_mask": "roi",
})
