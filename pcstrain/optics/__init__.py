"""Optics between camera and specimen: refraction through the triaxial cell wall."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "camera_fluid_rays": "cell", "project_through_cell": "cell", "trace_into_cell": "cell",
})
