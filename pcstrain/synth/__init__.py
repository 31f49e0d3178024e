"""Analytic image synthesis: exact ground truth for tests, benchmarks and the demo."""
from pcstrain._lazy import attach

# Lazy (submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {})
