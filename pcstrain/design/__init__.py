"""Rig design before it is built: camera layout for depth resolution, depth of field, speckle."""
