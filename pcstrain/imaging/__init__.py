"""Image-level primitives shared by calibration and tracking (no cameras, no 3-D)."""
from pcstrain._lazy import attach

# Lazy (submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {})
