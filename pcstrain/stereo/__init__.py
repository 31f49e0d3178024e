"""Stereo: correspondences between cameras to 3-D points."""
