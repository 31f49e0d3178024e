"""Optics between camera and specimen: refraction through the triaxial cell wall."""
