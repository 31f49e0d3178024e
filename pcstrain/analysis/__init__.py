"""Analyses on strain fields: surface strain, triaxial cylinders, contact patches, smoothing."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "surface_strain": "strain", "secant_modulus": "cylinder", "zone_strains": "cylinder",
    "find_section_peaks": "contact_patch", "force_correlation": "contact_patch", "section": "contact_patch",
})
