"""Cameras: the pinhole + Brown model, rigs, and calibration (boards, DLT, cell-wall sheet)."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "Camera": "model", "Cell": "rig", "Rig": "rig", "calibrate_camera": "boards", "calibrate_stereo": "boards",
    "detect": "boards", "parse_board": "boards", "calibrate_from_targets": "dlt", "calibrate_sheet_image": "sheet",
    "load_sheet": "sheet",
})
