"""Triaxial specimens: zone-averaged axial, circumferential, radial and volumetric strain,
secant Young's modulus and Poisson's ratio (the triaxial paper's quantities).

Zones are height fractions of the specimen measured along its axis from the lowest
reference point: the whole height H is (0, 1), the middle third H/3 is (1/3, 2/3).
Two measures are given per zone: the mean of the CST point strains inside it, and
the gauge strain from the change of the zone's length (mean axial position of the
points in its top band minus its bottom band), as an LVDT pair would measure it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from pcstrain.analysis.strain import StrainField
from pcstrain.errors import InputError
from pcstrain.io.tables import read_columns

ZONES = {"H": (0.0, 1.0), "H/3": (1.0 / 3.0, 2.0 / 3.0)}


@dataclass
class ZoneStrains:
    """Per-frame strains (F,) averaged over one zone."""

    name: str
    axial: np.ndarray
    circumferential: np.ndarray
    radial: np.ndarray
    volumetric: np.ndarray
    axial_gauge: np.ndarray
    n_points: np.ndarray


def _heights(field: StrainField) -> tuple[np.ndarray, float, float]:
    cyl = field.cylinders[0]
    z = (field.positions[0] - cyl.point) @ cyl.axis
    lo, hi = np.nanmin(z), np.nanmax(z)
    if not hi > lo:
        raise InputError("cylinder: the reference points have no height along the axis")
    return z, lo, hi


def zone_strains(field: StrainField, zones: dict[str, tuple[float, float]] | None = None,
                 band: float = 0.05) -> dict[str, ZoneStrains]:
    """Zone averages for every frame; ``band`` is the height fraction of a gauge end band."""
    if field.surface != "cylinder":
        raise InputError("zone strains need a cylinder strain field (surface='cylinder')")
    zones = ZONES if zones is None else zones
    z, lo, hi = _heights(field)
    H = hi - lo
    out = {}
    for name, (a, b) in zones.items():
        if not 0 <= a < b <= 1:
            raise InputError(f"zone {name}: need 0 <= start < end <= 1, got ({a}, {b})")
        zl, zh = lo + a * H, lo + b * H
        inside = (z >= zl - 1e-9) & (z <= zh + 1e-9)
        bottom = inside & (z <= zl + band * H)
        top = inside & (z >= zh - band * H)
        vals = {}
        for comp in ("e_axial", "e_circ", "e_radial"):
            v = np.where(inside[None], field[comp], np.nan)
            vals[comp] = np.nanmean(v, axis=1) if np.any(inside) else np.full(len(v), np.nan)
        axis = field.cylinders[0].axis
        zf = np.einsum("fnk,k->fn", field.positions, axis)
        L = np.nanmean(np.where(top[None], zf, np.nan), axis=1) - np.nanmean(np.where(bottom[None], zf, np.nan), axis=1)
        gauge = L / L[0] - 1 if field.measure in ("stretch", "small") else _from_stretch(L / L[0], field.measure)
        ea, er = vals["e_axial"], vals["e_radial"]
        lam_a, lam_r = _to_stretch(ea, field.measure), _to_stretch(er, field.measure)
        vol = lam_a * lam_r ** 2 - 1
        count = np.sum(inside[None] & np.isfinite(field["e_axial"]), axis=1)
        out[name] = ZoneStrains(name, ea, vals["e_circ"], er, vol, gauge, count)
    return out


def _to_stretch(e: np.ndarray, measure: str) -> np.ndarray:
    return {"stretch": 1 + e, "small": 1 + e, "green": np.sqrt(1 + 2 * e), "log": np.exp(e)}[measure]


def _from_stretch(lam: np.ndarray, measure: str) -> np.ndarray:
    return {"stretch": lam - 1, "small": lam - 1, "green": 0.5 * (lam ** 2 - 1), "log": np.log(lam)}[measure]


def read_stress_csv(path: str | os.PathLike, n_frames: int, column: str | None = None) -> np.ndarray:
    """Deviator stress by frame from a CSV with a ``frame`` column (kPa or any unit).

    Every frame of the strain series must have a stress value.
    """
    frames, stress = read_columns(path, "frame", column)
    out = np.full(n_frames, np.nan)
    f = frames.astype(int)
    ok = (f >= 0) & (f < n_frames)
    out[f[ok]] = stress[ok]
    if np.isnan(out).any():
        raise InputError(f"{path}: no stress for frame {int(np.flatnonzero(np.isnan(out))[0])}")
    return out


def secant_modulus(stress: np.ndarray, axial: np.ndarray, radial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E_sec = (q - q0) / e_a (compression positive in both) and nu = -e_r / e_a, per frame.

    Frame 0 (no strain) has NaN for both.
    """
    q = np.asarray(stress, float) - stress[0]
    ea = np.asarray(axial, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        E = np.where(ea != 0, -q / ea, np.nan)
        nu = np.where(ea != 0, -np.asarray(radial, float) / ea, np.nan)
    E[0] = nu[0] = np.nan
    return E, nu
