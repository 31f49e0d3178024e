"""Files in and out: images, calibration.json, other tools' calibrations, atomic writes."""
