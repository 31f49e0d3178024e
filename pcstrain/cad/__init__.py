"""CAD accuracy comparison: register a measured cloud to a CAD mesh, measure point-to-mesh error."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {"load_mesh": "meshes"})
