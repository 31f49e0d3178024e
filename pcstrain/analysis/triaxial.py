"""The triaxial paper's tables: global strains from the apparatus, Table-1 figures, E_sec scatter.

Global measurements are what the apparatus reads outside the cell: the loading ram's
displacement (``ram_mm``, compression positive) over the specimen height gives the
global axial strain, the specimen's volume change (``dvol_mm3``, negative when it
shrinks; 0 throughout undrained loading) over its initial volume the volumetric
strain, and the two together the global radial strain of a specimen assumed to stay
a cylinder.
"""
from __future__ import annotations

import logging

import numpy as np

from pcstrain.analysis.cylinder import ZoneStrains, secant_modulus
from pcstrain.analysis.smoothing import noise_level
from pcstrain.errors import InputError

log = logging.getLogger(__name__)


def global_strains(ram_mm: np.ndarray, dvol_mm3: np.ndarray, height_mm: float, radius_mm: float) -> ZoneStrains:
    """Global strains per frame from the apparatus' ram travel and volume change.

    Parameters
    ----------
    ram_mm, dvol_mm3 : (F,) ndarray
        Ram displacement (mm, compression positive) and specimen volume change (mm³) per frame; an
        all-NaN array leaves the strains that need it NaN.
    height_mm, radius_mm : float
        The specimen's initial height and radius (mm).

    Returns
    -------
    ZoneStrains
        Named ``global``: axial from the ram, volumetric from the volume, radial from both
        (circumferential and gauge strains NaN).

    Raises
    ------
    InputError
        When ``height_mm`` is not a positive number.
    """
    if height_mm is None or not height_mm > 0:
        raise InputError(f"height_mm {height_mm}: the specimen's initial height must be > 0")
    ram, dvol = np.asarray(ram_mm, float), np.asarray(dvol_mm3, float)
    n_frames = len(ram)
    axial = -(ram - ram[0]) / height_mm
    vol = (dvol - dvol[0]) / (np.pi * radius_mm ** 2 * height_mm)
    with np.errstate(invalid="ignore"):
        radial = np.sqrt((1 + vol) / (1 + axial)) - 1
    nan = np.full(n_frames, np.nan)
    return ZoneStrains("global", axial, nan, radial, vol, nan, np.zeros(n_frames, int))


def first_loading_value(axial: np.ndarray, values: np.ndarray, level: float) -> float:
    """``values`` interpolated to |axial| = ``level`` on the first loading from frame 0.

    Linear between the last frame below the level and the first frame at or beyond it;
    NaN if no frame reaches it.
    """
    ea = np.abs(np.asarray(axial, float))
    beyond = np.flatnonzero(ea >= level)
    if not beyond.size or beyond[0] == 0:
        return float("nan")
    k = beyond[0]
    w = (level - ea[k - 1]) / (ea[k] - ea[k - 1])
    return float((1 - w) * values[k - 1] + w * values[k])


def axial_sigma(zone: ZoneStrains) -> np.ndarray:
    """Standard deviation (F,) of a zone's axial strain: from its circumferential sectors' spread
    (one frame suffices), or for the apparatus' global row, which has no sectors, the noise of its
    own series (second differences: a densely sampled smooth loading)."""
    if zone.axial_se is not None:
        return np.asarray(zone.axial_se, float)
    ea = np.asarray(zone.axial, float)
    return np.full(len(ea), noise_level(ea) if len(ea) >= 3 else np.nan)


def modulus_scatter(zone: ZoneStrains) -> np.ndarray:
    """Relative scatter (one standard deviation) of E_sec per frame: :func:`axial_sigma` over |e_a|;
    NaN at frame 0. The sectors' spread is the random part of the error: an error common to the
    whole zone is not in it, so read it as a lower bound."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = axial_sigma(zone) / np.abs(np.asarray(zone.axial, float))
    rel[0] = np.nan
    return rel


def table1(zones: dict[str, ZoneStrains], stress: np.ndarray, e_level: float = 1e-4,
           nu_level: float = 5e-4) -> list[dict]:
    """The paper's Table 1 per zone: E_sec at |e_a| = ``e_level`` and nu at ``nu_level``, with e_a
    the zone's :func:`zone_axial` strain and nu from :func:`zone_radial`.

    Parameters
    ----------
    zones : zone strains by name (a ``global`` entry from :func:`global_strains` included)
    stress : deviator stress per frame, kPa, compression positive
    e_level, nu_level : axial strain levels (plain ratios)

    Returns
    -------
    list of dict rows: zone, E_sec_mpa, E_scatter_pct (the modulus' relative scatter at
    that level, from the series' noise), nu.
    """
    rows = []
    q = np.asarray(stress, float) - stress[0]
    for name, z in zones.items():
        # Signed strains at the level, so compression (e_a < 0, q > 0) and extension both come out right.
        ea = zone_axial(z)
        ea_e, q_at = (first_loading_value(ea, v, e_level) for v in (ea, q))
        ea_nu, er_at = (first_loading_value(ea, v, nu_level) for v in (ea, zone_radial(z)))
        beyond = np.flatnonzero(np.abs(ea) >= e_level)
        sigma = axial_sigma(z)[beyond[0]] if beyond.size else np.nan  # the first frame at the level or beyond
        if np.isnan(q_at):
            log.warning("zone %s: the axial strain never reaches %.3g %%; no E_sec there", name, 100 * e_level)
        rows.append({"zone": name, "E_sec_mpa": -q_at / ea_e / 1000.0, "E_scatter_pct": 100 * sigma / e_level,
                     "nu": -er_at / ea_nu})
    return rows


def zone_axial(zone: ZoneStrains) -> np.ndarray:
    """The axial strain E_sec and nu are taken from: a zone's fitted end-ring gauge strain (the change
    of its length over its length, the triaxial paper's average over H or H/3 and what LVDTs read,
    from the fit of the zone's whole displacement field), its band-centroid gauge where no fit
    exists, or the apparatus' own axial strain for the global row."""
    if zone.members is None:
        return zone.axial
    return zone.axial_gauge if zone.axial_fit is None else zone.axial_fit


def zone_radial(zone: ZoneStrains) -> np.ndarray:
    """The radial strain nu is taken from: a zone's fitted zone-mean radial strain (see
    :mod:`pcstrain.analysis.zonefit`), the mean of its point strains where no fit exists, or the
    apparatus' global radial strain."""
    return zone.radial if zone.radial_fit is None else zone.radial_fit


def moduli(zones: dict[str, ZoneStrains], stress: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """E_sec (kPa) and nu per frame for every zone, from :func:`zone_axial` and :func:`zone_radial`."""
    return {name: secant_modulus(stress, zone_axial(z), zone_radial(z)) for name, z in zones.items()}
