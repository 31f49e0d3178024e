"""Figures: strain maps and plots, written off screen."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "animate": "animation", "strain_map": "maps", "histogram_plot": "plots", "load_plot": "plots",
    "modulus_plot": "plots", "unrolled_map": "plots",
})
