"""Meshes on point clouds: surfaces, CST triangulation, CST strain, rigid-body fits."""
