"""Stereo: correspondences between cameras to 3-D points."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "StereoReconstructor": "reconstruct",
})
