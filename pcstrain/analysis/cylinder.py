"""Triaxial specimens: zone-averaged axial, circumferential, radial and volumetric strain,
gauge strain, secant Young's modulus and Poisson's ratio (the triaxial paper's quantities).

Zones are height fractions of the specimen measured along its axis from the lowest
reference point: the whole height H is (0, 1), the middle third H/3 is (1/3, 2/3).

Every zone is a fixed set of material points: the points of the zone that have a
strain in every frame of the series. A point lost in any frame is left out of every
frame, so a zone mean or a gauge length never jumps because a point happens to be
lost in one frame, and every frame of the series describes the same material. A frame
that lost more than half of frame 0's points (a textureless or blurred image) is left
out instead (its rows NaN, warned about), so it cannot shrink every other frame's set.
The zone gives, per frame:

- the mean of the CST point strains of that set (``axial``, ``circumferential``,
  ``radial``; the radial column is whatever estimator the strain field used, see
  :func:`pcstrain.analysis.strain.surface_strain`),
- the volumetric strain (1 + e_a)(1 + e_r)^2 - 1 from the mean stretches,
- the gauge strain: the change of the distance along the specimen axis between the
  centroids of the set's points in the zone's top and bottom bands, as a pair of LVDTs
  fixed to the specimen would read it. The axis direction is the one fitted to the set
  in that frame, so a tilting specimen does not shorten the gauge,
- the fitted radial and axial strain (``radial_fit``, ``axial_fit``): one least-squares
  fit of the set's whole displacement field by a rigid motion of an axisymmetric stretch
  (:mod:`pcstrain.analysis.zonefit`), the zone-mean radial strain and the end-ring gauge
  strain from every point of the zone, 2-3 times less noisy than the two above; E_sec and
  nu are taken from these (:func:`pcstrain.analysis.triaxial.zone_axial`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pcstrain.analysis.strain import StrainField
from pcstrain.analysis.zonefit import MIN_POINTS as FIT_MIN_POINTS, fit_zone
from pcstrain.errors import InputError
from pcstrain.mesh.surfaces import fit_cylinder, unroll

log = logging.getLogger(__name__)

ZONES = {"H": (0.0, 1.0), "H/3": (1.0 / 3.0, 2.0 / 3.0)}
#: Circumferential sectors whose spread gives a zone mean's standard error.
SECTORS = 8
#: A zone whose fixed material set keeps less than this fraction of its frame-0 points is warned about.
MIN_KEPT = 0.5
#: A zone fit whose residual exceeds this many times its best frame's and FIT_MISFIT_MM is warned about.
FIT_MISFIT_FACTOR = 10.0
FIT_MISFIT_MM = 0.005


@dataclass
class ZoneStrains:
    """Per-frame strains (F,) over one zone's fixed set of material points (``n_points`` of them)."""

    name: str
    axial: np.ndarray
    circumferential: np.ndarray
    radial: np.ndarray
    volumetric: np.ndarray
    axial_gauge: np.ndarray
    n_points: np.ndarray
    members: np.ndarray | None = None  # (N,) bool: the zone's fixed material set
    axial_se: np.ndarray | None = None  # (F,) standard error of ``axial`` from its circumferential sectors
    radial_fit: np.ndarray | None = None  # (F,) zone-mean radial strain of the zone's displacement fit
    axial_fit: np.ndarray | None = None  # (F,) end-ring gauge strain of the zone's displacement fit
    fit_rms_mm: np.ndarray | None = None  # (F,) RMS residual of that fit


def parse_zones(text: str) -> dict[str, tuple[float, float]]:
    """``NAME=A:B,...`` (height fractions, each a number or a fraction such as 1/3) into a zone dict.

    Raises
    ------
    InputError
        On a malformed item, a repeated name or a range outside 0 <= A < B <= 1.
    """
    zones: dict[str, tuple[float, float]] = {}
    for item in text.split(","):
        name, sep, rng = item.strip().partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            a, b = _fraction(lo), _fraction(hi)
        except (ValueError, ZeroDivisionError):
            a = b = None
        if not sep or not colon or not name or a is None:
            raise InputError(f"`zones` {item!r}: expected NAME=A:B with height fractions, e.g. mid=1/3:2/3")
        if name in zones:
            raise InputError(f"`zones`: zone {name!r} given twice")
        if not 0 <= a < b <= 1:
            raise InputError(f"`zones` {item!r}: need 0 <= A < B <= 1")
        zones[name] = (a, b)
    return zones


def _fraction(text: str) -> float:
    num, slash, den = text.strip().partition("/")
    value = float(num) / float(den) if slash else float(num)
    if not np.isfinite(value):
        raise ValueError(text)
    return value


def zone_strains(field: StrainField, zones: dict[str, tuple[float, float]] | None = None,
                 band: float = 0.05) -> dict[str, ZoneStrains]:
    """Zone strains of a cylinder strain field for every frame.

    Parameters
    ----------
    field : StrainField
        A ``cylinder`` strain field.
    zones : dict, optional
        Name -> (start, end) height fractions; default H and H/3.
    band : float
        Height fraction of the specimen taken by each gauge end band.

    Returns
    -------
    dict of ZoneStrains, by zone name.

    Raises
    ------
    InputError
        If the field is not a cylinder field, a zone range is invalid, or a zone has no
        point with a strain in every frame.
    """
    if field.surface != "cylinder":
        raise InputError("zone strains need a cylinder strain field (surface='cylinder')")
    return zone_strains_of(field.positions, field["e_axial"], field["e_circ"], field["e_radial"], field.measure,
                           zones, band)


def zone_strains_of(positions: np.ndarray, axial: np.ndarray, circ: np.ndarray, radial: np.ndarray,
                    measure: str = "stretch", zones: dict[str, tuple[float, float]] | None = None,
                    band: float = 0.05) -> dict[str, ZoneStrains]:
    """:func:`zone_strains` on plain arrays: positions (F, N, 3) and point strains (F, N), NaN where lost.

    The specimen axis is fitted to frame 0's points.
    """
    zones = ZONES if zones is None else zones
    if not 0 < band < 0.5:
        raise InputError(f"gauge band {band}: need a height fraction between 0 and 0.5")
    positions = np.asarray(positions, float)
    strains = np.stack([np.asarray(axial, float), np.asarray(circ, float), np.asarray(radial, float)], axis=-1)
    have = np.all(np.isfinite(strains), axis=2) & np.all(np.isfinite(positions), axis=2)
    # A frame that lost most of its points (a textureless or blurred image) is left out (NaN) rather
    # than allowed to shrink every frame's material set to the few points it kept.
    usable = have[:, have[0]].mean(axis=1) >= MIN_KEPT if have[0].any() else np.zeros(len(have), bool)
    if not usable.all():
        bad = np.flatnonzero(~usable)
        log.warning("frames %s: fewer than %d %% of frame 0's points have a strain; left out of the zones (NaN)",
                    ", ".join(map(str, bad[:10])) + (" ..." if len(bad) > 10 else ""), int(100 * MIN_KEPT))
    kept = have[usable].all(axis=0)  # the fixed material set: a strain in every usable frame
    cyl = fit_cylinder(positions[0][have[0]])
    z = (positions[0] - cyl.point) @ cyl.axis
    arc = unroll(positions[0], cyl)[:, 0]
    lo, hi = np.nanmin(z[have[0]]), np.nanmax(z[have[0]])
    if not hi > lo:
        raise InputError("cylinder: the reference points have no height along the axis")
    H = hi - lo
    # Each frame's own axis direction (well determined even on a partial arc, unlike its position), so a
    # tilting specimen does not shorten the gauge.
    axes = np.array([fit_cylinder(p[kept], axis_guess=cyl.axis).axis if f and ok and kept.sum() >= 6 else cyl.axis
                     for f, (p, ok) in enumerate(zip(positions, usable))])
    out = {}
    for name, (a, b) in zones.items():
        if not 0 <= a < b <= 1:
            raise InputError(f"zone {name}: need 0 <= start < end <= 1, got ({a}, {b})")
        zl, zh = lo + a * H, lo + b * H
        inside = (z >= zl - 1e-9) & (z <= zh + 1e-9) & have[0]
        members = inside & kept
        if not members.any():
            raise InputError(f"zone {name}: none of its {int(inside.sum())} points has a strain in every frame")
        if members.sum() < MIN_KEPT * inside.sum():
            log.warning("zone %s: only %d of its %d points have a strain in every frame; its means and gauge use "
                        "those", name, int(members.sum()), int(inside.sum()))
        mean = strains[:, members].mean(axis=1)
        mean[~usable] = np.nan
        gauge = _gauge(positions, axes, members & (z <= zl + band * H), members & (z >= zh - band * H), measure)
        if gauge is None:
            log.warning("zone %s: a gauge end band has no point with a strain in every frame; no gauge strain", name)
            gauge = np.full(len(positions), np.nan)
        gauge[~usable] = np.nan
        lam_a, lam_r = _to_stretch(mean[:, 0], measure), _to_stretch(mean[:, 2], measure)
        vol = lam_a * lam_r ** 2 - 1
        count = np.where(usable, int(members.sum()), 0)
        se = _sector_error(strains[:, members, 0], arc[members])
        se[~usable] = np.nan
        fit = _fitted(positions, members, cyl, usable, measure)
        out[name] = ZoneStrains(name, mean[:, 0], mean[:, 1], mean[:, 2], vol, gauge, count, members, se, *fit)
    return out


def _fitted(positions: np.ndarray, members: np.ndarray, cyl, usable: np.ndarray,
            measure: str) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The zone's fitted radial and axial strain in ``measure`` and the fit's RMS residual (NaN where
    a frame is not usable; None for a zone too small to fit, whose E_sec and nu then come from its
    point-strain mean and band gauge)."""
    if members.sum() < FIT_MIN_POINTS:
        log.warning("zone of %d points: too few for the displacement fit; nu and E_sec from its point strains",
                    int(members.sum()))
        return None, None, None
    fit = fit_zone(np.where(usable[:, None, None], positions, np.nan), members, cyl)
    # Where the model holds the residual is the points' noise, alike in every frame; far above it the
    # zone is no longer a stretched cylinder (a shear band, a bulge of its own) and the fit is a model's.
    later = fit.rms_mm[1:]
    if np.isfinite(later).sum() >= 2:
        noise = float(np.nanmin(later))
        odd = np.flatnonzero(fit.rms_mm > max(FIT_MISFIT_FACTOR * noise, FIT_MISFIT_MM))
        if odd.size:
            log.warning("frames %s: the zone's axisymmetric fit leaves %.3g mm RMS (%.2g mm in its best frame); "
                        "the zone is not a stretched cylinder there, so its fitted strains describe a model",
                        ", ".join(map(str, odd[:10])), float(fit.rms_mm[odd].max()), noise)
    return _from_stretch(1 + fit.radial, measure), _from_stretch(1 + fit.axial, measure), fit.rms_mm


def _sector_error(values: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Standard error (F,) of the mean of ``values`` (F, M) from the spread of the means of equal-count
    sectors along the arc: sectors share no points, so (unlike neighbouring CST strains) their
    errors are nearly independent."""
    if len(arc) < 2 * SECTORS:
        return np.full(len(values), np.nan)
    groups = np.array_split(np.argsort(arc), SECTORS)
    means = np.stack([values[:, g].mean(axis=1) for g in groups], axis=1)
    return means.std(axis=1, ddof=1) / np.sqrt(SECTORS)


def _gauge(positions: np.ndarray, axes: np.ndarray, bottom: np.ndarray, top: np.ndarray,
           measure: str) -> np.ndarray | None:
    """Strain of the axial distance between the centroids of two fixed point sets, per frame."""
    if not bottom.any() or not top.any():
        return None
    d = positions[:, top].mean(axis=1) - positions[:, bottom].mean(axis=1)
    L = np.einsum("fk,fk->f", d, axes)
    return _from_stretch(L / L[0], measure)


def _to_stretch(e: np.ndarray, measure: str) -> np.ndarray:
    return {"stretch": 1 + e, "small": 1 + e, "green": np.sqrt(1 + 2 * e), "log": np.exp(e)}[measure]


def _from_stretch(lam: np.ndarray, measure: str) -> np.ndarray:
    return {"stretch": lam - 1, "small": lam - 1, "green": 0.5 * (lam ** 2 - 1), "log": np.log(lam)}[measure]


def secant_modulus(stress: np.ndarray, axial: np.ndarray, radial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E_sec = (q - q0) / e_a (compression positive in both) and nu = -e_r / e_a, per frame.

    Parameters
    ----------
    stress : (F,) ndarray
        Deviator stress q per frame (kPa gives E_sec in kPa).
    axial, radial : (F,) ndarray
        Axial and radial strain per frame.

    Returns
    -------
    E_sec, nu : (F,) ndarray
        NaN at frame 0 (no strain).
    """
    q = np.asarray(stress, float) - stress[0]
    ea = np.asarray(axial, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        E = np.where(ea != 0, -q / ea, np.nan)
        nu = np.where(ea != 0, -np.asarray(radial, float) / ea, np.nan)
    E[0] = nu[0] = np.nan
    return E, nu
