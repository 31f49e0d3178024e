"""Runs: the resumable, parallel reconstruction of a series and the demo, above io, below the command line."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "reconstruct_series": "run", "reconstruct_pairs": "pairs", "run_demo": "demo", "write_report": "report",
})
