"""Meshes on point clouds: surfaces, CST triangulation, CST strain, rigid-body fits."""
from pcstrain._lazy import attach

# Lazy (submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "unroll": "surfaces", "fit_plane": "surfaces", "plane_coords": "surfaces", "fit_cylinder": "surfaces",
})
