"""Cameras: the pinhole + Brown model, rigs, and calibration (boards, DLT, cell-wall sheet)."""
