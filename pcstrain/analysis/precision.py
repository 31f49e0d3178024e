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
STRAINS = {"e_axial": "axial", "e_circ": "circumferential", "e_radial": "radial", "e_axial_gauge": "axial_gauge"}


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


def _scatter(values: np.ndarray, n: int) -> tuple[float, float]:
    """Standard deviation over axis 0 (per column, RMS over columns), raw and after an n-frame average."""
    def sd(v):
        return float(np.sqrt(np.nanmean(np.nanvar(v, axis=0))))
    half = n // 2
    averaged = moving_average(values, n, axis=0)[half:len(values) - half]
    return sd(values), sd(averaged) if len(averaged) > 1 else float("nan")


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
    if n < 1:
        raise InputError(f"--smooth {n}: the window must be at least 1 frame")
    if F < n + 2:
        raise InputError(f"precision: {F} frames, need at least {n + 2} for an average over {n}")
    still = rigid_removed(np.asarray(positions, float))
    out = []
    for name, z in zones.items():
        pts = still[:, z.members]  # (F, M, 3): the scatter of each coordinate, summed per point
        raw, avg = (np.sqrt(3) * s for s in _scatter(pts.reshape(F, -1), n))
        strain, strain_avg = {}, {}
        for col, attr in STRAINS.items():
            strain[col], strain_avg[col] = _scatter(getattr(z, attr)[1:, None], n)
        out.append(ZonePrecision(name, int(z.members.sum()), raw, avg, strain, strain_avg))
    return out
