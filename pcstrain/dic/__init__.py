"""2-D subset DIC: images in, correspondences out. Knows nothing of cameras or 3-D."""
