"""Analyses on strain fields: surface strain, triaxial cylinders, contact patches, smoothing."""
