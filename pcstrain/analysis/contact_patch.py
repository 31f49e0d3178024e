"""Tyre contact patches: strain sections in a band, peaks, force correlation, stiffness.

Coordinates are the plane strain field's own: longitudinal along the local x axis
(world X projected), lateral along y. Sections take the points whose lateral
coordinate lies in a band and order them along the longitudinal one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks
from scipy.stats import linregress

from pcstrain.analysis.smoothing import moving_average
from pcstrain.errors import InputError

#: Least prominence (strain) of a section's peak: 100 microstrain, about the strain noise of stereo DIC
#: over a mesh of a few mm. A section without noise (a frame identical to the reference) estimates its
#: noise as zero, and every ripple of rounding would otherwise stand out as a peak.
PEAK_FLOOR = 1e-4


@dataclass
class Section:
    """Strain along a line: positions ``s`` (mm), raw and smoothed values, point indices."""

    s: np.ndarray
    raw: np.ndarray
    smooth: np.ndarray
    index: np.ndarray


@dataclass
class Peak:
    s: float
    value: float
    prominence: float
    kind: str  # "max" or "min"


def section(coords: np.ndarray, values: np.ndarray, band: tuple[float, float], smooth: int = 5,
            lateral_axis: int = 1) -> Section:
    """Values of the points in a band across the patch, ordered along it.

    Parameters
    ----------
    coords : (N, 2) ndarray
        The points' in-plane coordinates, mm.
    values : (N,) ndarray
        The values to section (e.g. a strain component); NaN points are left out.
    band : (float, float)
        Points with ``band[0] <= coords[:, lateral_axis] <= band[1]`` are taken.
    smooth : int
        Moving-average window (points) of the smoothed values.
    lateral_axis : int
        The coordinate across the band; the section runs along the other.

    Returns
    -------
    Section

    Raises
    ------
    InputError
        When no point lies in the band.
    """
    coords = np.asarray(coords, float)
    lat = coords[:, lateral_axis]
    lon = coords[:, 1 - lateral_axis]
    pick = np.flatnonzero((lat >= band[0]) & (lat <= band[1]) & np.isfinite(lon))
    if len(pick) == 0:
        raise InputError(f"section: no points with lateral coordinate in [{band[0]}, {band[1]}] mm")
    order = pick[np.argsort(lon[pick], kind="stable")]
    raw = np.asarray(values, float)[order]
    return Section(lon[order], raw, moving_average(raw, smooth), order)


def find_section_peaks(sec: Section, prominence: float) -> list[Peak]:
    """Maxima and minima of the smoothed section standing out by at least ``prominence``.

    Parameters
    ----------
    sec : Section
    prominence : float
        In the section's value units (strain).

    Returns
    -------
    list of Peak
        In order along the section.
    """
    y = sec.smooth
    ok = np.isfinite(y)
    idx = np.flatnonzero(ok)
    peaks = []
    for sign, kind in ((1, "max"), (-1, "min")):
        found, props = find_peaks(sign * y[ok], prominence=prominence)
        for k, prom in zip(found, props["prominences"]):
            peaks.append(Peak(float(sec.s[idx[k]]), float(y[idx[k]]), float(prom), kind))
    return sorted(peaks, key=lambda p: p.s)


@dataclass
class Correlation:
    slope: float
    intercept: float
    r2: float
    n: int


def force_correlation(strain: np.ndarray, strain_samples: np.ndarray, force: np.ndarray, force_samples: np.ndarray) -> Correlation:
    """Linear fit of force against strain, matching the two series by sample number.

    Parameters
    ----------
    strain, strain_samples : (n,) ndarray
        Strain and the sample number of each value.
    force, force_samples : (m,) ndarray
        Force (any unit) and the sample number of each value.

    Returns
    -------
    Correlation
        Slope, intercept, R² and the number of samples in both series.

    Raises
    ------
    InputError
        When fewer than three samples are common to both series.
    """
    common, i, j = np.intersect1d(np.asarray(strain_samples, int), np.asarray(force_samples, int), return_indices=True)
    x, y = np.asarray(strain, float)[i], np.asarray(force, float)[j]
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        raise InputError(f"correlation: {int(ok.sum())} samples common to strain and force, need at least 3")
    fit = linregress(x[ok], y[ok])
    return Correlation(float(fit.slope), float(fit.intercept), float(fit.rvalue ** 2), int(ok.sum()))


def vertical_stiffness(load: np.ndarray, deflection: np.ndarray, d1: float, d2: float) -> float:
    """Secant stiffness (load units per mm) between deflections d1 and d2 of a load-deflection curve."""
    d = np.asarray(deflection, float)
    F = np.asarray(load, float)
    order = np.argsort(d)
    d, F = d[order], F[order]
    for v in (d1, d2):
        if not d[0] <= v <= d[-1]:
            raise InputError(f"stiffness: deflection {v} mm is outside the measured {d[0]}..{d[-1]} mm")
    if d1 == d2:
        raise InputError("stiffness: the two deflections must differ")
    return float((np.interp(d2, d, F) - np.interp(d1, d, F)) / (d2 - d1))


def patch_coordinates(reference: np.ndarray, centre: np.ndarray | None = None) -> np.ndarray:
    """In-surface coordinates (N, 2) of reference points: longitudinal and lateral, mm.

    The axes are the plane convention of the strain fields (x: world X projected on
    the best-fit plane of the points, y = n x x), so sections and strains agree; the
    origin is ``centre`` (a world point, projected on the plane) or else the points'
    centroid. Lost points (NaN) stay NaN.
    """
    from pcstrain.mesh.surfaces import fit_plane, plane_coords

    finite = np.all(np.isfinite(reference), axis=1)
    if finite.sum() < 3:
        raise InputError(f"contact patch: {int(finite.sum())} reference points with positions, need at least 3")
    plane = fit_plane(reference[finite])
    xy = plane_coords(reference, plane)
    origin = np.nanmean(xy[finite], axis=0) if centre is None else plane_coords(np.reshape(centre, (1, 3)), plane)[0]
    return xy - origin


@dataclass
class PatchAnalysis:
    """Per frame: the longitudinal section in the band, its peaks, the strain at the origin and the peak value."""

    component: str
    sections: list[Section]
    peaks: list[list[Peak]]
    at_origin: np.ndarray
    peak_value: np.ndarray


def analyse_sections(coords: np.ndarray, strain: np.ndarray, band: tuple[float, float], component: str,
                     smooth: int = 5, prominence: float | None = None) -> PatchAnalysis:
    """Sections of one strain component (F, N) in a lateral band, frame by frame.

    Parameters
    ----------
    coords : (N, 2) ndarray
        Longitudinal and lateral coordinates of the points (see :func:`patch_coordinates`).
    strain : (F, N) ndarray
        The component per frame (NaN: no strain).
    band : (float, float)
        Lateral band, mm.
    smooth : int
        Moving-average window along the section (points).
    prominence : float, optional
        How far a peak must stand out; default 4 times the noise of frame-to-frame
        differences of neighbouring section values, at least :data:`PEAK_FLOOR`.

    Returns
    -------
    PatchAnalysis
        ``at_origin`` is the smoothed value nearest the longitudinal origin (a virtual
        gauge at a fixed place); ``peak_value`` the smoothed extreme of largest magnitude.
    """
    sections, peaks, origin, extreme = [], [], [], []
    for values in np.asarray(strain, float):
        sec = section(coords, values, band, smooth)
        ok = np.isfinite(sec.smooth)
        if ok.sum() == 0:
            sections.append(sec), peaks.append([]), origin.append(np.nan), extreme.append(np.nan)
            continue
        noise = np.nanstd(np.diff(sec.raw[np.isfinite(sec.raw)])) / np.sqrt(2) if np.isfinite(sec.raw).sum() > 2 else 0
        prom = prominence if prominence is not None else max(4 * noise / np.sqrt(smooth), PEAK_FLOOR)
        sections.append(sec)
        peaks.append(find_section_peaks(sec, prom))
        idx = np.flatnonzero(ok)
        origin.append(float(sec.smooth[idx[np.argmin(np.abs(sec.s[idx]))]]))
        extreme.append(float(sec.smooth[idx[np.argmax(np.abs(sec.smooth[idx]))]]))
    return PatchAnalysis(component, sections, peaks, np.array(origin), np.array(extreme))
