"""Analytic image synthesis: exact ground truth for tests, benchmarks and the demo."""
from pcstrain._lazy import attach

# Lazy (submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "render_surface": "render:render", "Speckle": "speckle", "render_speckle": "speckle",
    "look_at": "rigs", "board_views": "rigs", "triaxial_rig": "rigs",
    "CylinderSpecimen": "scenes", "ThroughCell": "scenes", "render_specimen": "scenes", "specimen_speckle": "scenes",
    "DeflectedLiner": "tyre", "liner_images": "tyre", "liner_roi": "tyre", "paper_rig": "tyre",
})
