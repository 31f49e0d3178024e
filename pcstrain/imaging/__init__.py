"""Image-level primitives shared by calibration and tracking (no cameras, no 3-D)."""
