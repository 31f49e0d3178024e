"""Files in and out, one module per format: images, calibration.json, other tools' calibrations, tables, clouds."""
from pcstrain._lazy import attach

# Lazy (its public names and submodules load on first use): importing the package costs nothing.
__getattr__, __dir__, __all__ = attach(__name__, {
    "load_rig": "calibration", "save_rig": "calibration", "import_calibration": "imports", "read_grey": "images",
    "read_grey_u8": "images", "read_grey_u8_all": "images", "expand_glob": "images", "write_json": "jsonio",
})
