"""Rig design before it is built: camera layout for depth resolution, depth of field, speckle."""
from pcstrain._lazy import attach

# Lazy (submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {})
