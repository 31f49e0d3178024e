"""Exposure and lighting for a rolling tyre (the tyre paper's section 2.2, Eq. 8 and 9).

The surface moves at the vehicle's speed under the cameras; an image is sharp when it
moves less than ``blur_px`` pixels while the shutter is open. One pixel covers
pitch * Z / f on a surface Z away, divided by cos(phi / 2) for a camera panned by phi
(Eq. 8). The paper then reads the lighting power a shutter time needs off the
trendline fitted to its own rig's measurements, t = c / P with c = 0.0082 W s (Eq. 9):
that constant belongs to its cameras (gain 10 dB), lenses, lights and tyre, so a
different rig must measure its own. Units: mm, s, km/h, W.
"""
from __future__ import annotations

import numpy as np

from pcstrain.errors import InputError

#: Eq. 9's constant: shutter time times lighting power on the paper's rig, W s.
PAPER_LIGHT_CONSTANT = 0.0082


def _positive(**values: float) -> None:
    for name, v in values.items():
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive number, got {v}")


def pixel_footprint(pixel_pitch_mm: float, distance_mm: float, focal_length_mm: float, pan_rad: float = 0.0) -> float:
    """Length of surface one pixel covers, mm (Eq. 8).

    Parameters
    ----------
    pixel_pitch_mm : sensor pixel size, mm
    distance_mm : camera to surface along the rig's axis, mm
    focal_length_mm : lens focal length, mm
    pan_rad : the pair's pan angle phi, radians (each camera is turned by phi / 2)

    Returns
    -------
    float, mm per pixel

    Raises
    ------
    InputError
        On a non-positive length or a pan of 180 degrees or more.
    """
    _positive(pixel_pitch_mm=pixel_pitch_mm, distance_mm=distance_mm, focal_length_mm=focal_length_mm)
    if not 0 <= pan_rad < np.pi:
        raise InputError(f"pan_rad {pan_rad} must be in [0, pi)")
    return pixel_pitch_mm * distance_mm / focal_length_mm / np.cos(pan_rad / 2)


def shutter_time(footprint_mm: float, speed_kmh: float, blur_px: float = 1.0) -> float:
    """Longest shutter time (s) that keeps motion blur within ``blur_px`` at ``speed_kmh``."""
    _positive(footprint_mm=footprint_mm, speed_kmh=speed_kmh, blur_px=blur_px)
    return blur_px * footprint_mm / (speed_kmh / 3.6 * 1000.0)


def motion_blur(shutter_s: float, speed_kmh: float, footprint_mm: float) -> float:
    """Pixels the surface moves while the shutter is open."""
    _positive(shutter_s=shutter_s, speed_kmh=speed_kmh, footprint_mm=footprint_mm)
    return shutter_s * speed_kmh / 3.6 * 1000.0 / footprint_mm


def lighting_power(shutter_s: float, constant: float = PAPER_LIGHT_CONSTANT) -> float:
    """Lighting power (W) a shutter time needs by Eq. 9, t = constant / P (the rig's own measured constant)."""
    _positive(shutter_s=shutter_s, constant=constant)
    return constant / shutter_s


def exposure_time(power_w: float, constant: float = PAPER_LIGHT_CONSTANT) -> float:
    """Shutter time (s) that gives a well exposed image with ``power_w`` of light (Eq. 9)."""
    _positive(power_w=power_w, constant=constant)
    return constant / power_w
