"""Precision from a static series (the triaxial paper's stationary test).

The specimen does not move between frames, so whatever the series shows is noise
(and rigid drift of the cameras or the cell, removed first). Per zone: the scatter of
each point's 3-D position over the frames after the best-fit rigid motion of every
frame onto frame 0 is removed (mm, RMS over the zone's points), and the scatter of the
zone's strains over the frames; both raw and after a centred moving average of N
frames (the paper uses 5; only frames whose whole window exists count).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.analysis.cylinder import ZoneStrains
from pcstrain.analysis.smoothing import moving_average
from pcstrain.errors import InputError
from pcstrain.mesh.rigid import fit_rigid

#: Zone strain series reported by :func:`static_precision`, by the name used in its tables.
STRAINS = {"e_axial": "axial", "e_circ": "circumferential", "e_radial": "radial", "e_axial_gauge": "axial_gauge",
           "e_radial_fit": "radial_fit", "e_axial_fit": "axial_fit"}


@dataclass
class ZonePrecision:
    """One zone's precision: ``point_mm`` and each strain's standard deviation, raw and averaged."""

    zone: str
    n_points: int
    point_mm: float
    point_mm_averaged: float
    strain: dict[str, float]
    strain_averaged: dict[str, float]


def rigid_removed(positions: np.ndarray) -> np.ndarray:
    """Positions (F, N, 3) with each frame's best-fit rigid motion onto frame 0 undone."""
    return np.stack([positions[0]] + [fit_rigid(positions[0], p).remove(p) for p in positions[1:]])


def _sd(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.nanvar(v, axis=0))


def _averaged(values: np.ndarray, n: int) -> np.ndarray:
    """The frames of an n-frame centred moving average whose whole window exists."""
    half = n // 2
    return moving_average(values, n, axis=0)[half:len(values) - half]


def point_precision(positions: np.ndarray, n: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Each point's 3-D scatter (N,) in mm over a static series, after every frame's rigid motion onto
    frame 0 is removed: raw, and after an ``n``-frame moving average. NaN for a point seen in fewer
    than two frames."""
    still = rigid_removed(np.asarray(positions, float))
    with np.errstate(invalid="ignore"):
        raw = np.sqrt(np.sum(_sd(still) ** 2, axis=-1))
        avg = np.sqrt(np.sum(_sd(_averaged(still, n)) ** 2, axis=-1))
    return raw, avg


def static_precision(positions: np.ndarray, zones: dict[str, ZoneStrains], n: int = 5) -> list[ZonePrecision]:
    """Per-zone precision of a static series.

    Parameters
    ----------
    positions : (F, N, 3) mm, NaN where lost
    zones : the result of :func:`pcstrain.analysis.cylinder.zone_strains` on the same series
    n : moving-average window in frames

    Returns
    -------
    list of ZonePrecision, in the order of ``zones``.

    Raises
    ------
    InputError
        With fewer than ``n + 2`` frames (too few to see the averaged scatter).
    """
    F = len(positions)
    if n < 1 or n % 2 == 0:
        raise InputError(f"`n` {n}: the window must be an odd number of frames (a centred average)")
    if F < n + 2:
        raise InputError(f"precision: {F} frames, need at least {n + 2} for an average over {n}")
    raw, avg = point_precision(positions, n)
    out = []
    for name, z in zones.items():
        strain, strain_avg = {}, {}
        for col, attr in STRAINS.items():
            values = getattr(z, attr)
            if values is None:  # a zone too small for the displacement fit
                strain[col] = strain_avg[col] = float("nan")
                continue
            series = values[1:]  # frame 0 is the reference itself: no scatter of its own
            strain[col], strain_avg[col] = float(_sd(series)), float(_sd(_averaged(series, n)))
        rms = lambda v: float(np.sqrt(np.nanmean(v[z.members] ** 2)))  # noqa: E731
        out.append(ZonePrecision(name, int(z.members.sum()), rms(raw), rms(avg), strain, strain_avg))
    return out
