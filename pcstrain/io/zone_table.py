"""zones.csv and its companions (Table 1, static precision) of ``pcstrain triaxial``."""
from __future__ import annotations

import csv
import os

import numpy as np

from pcstrain.analysis.cylinder import ZoneStrains
from pcstrain.analysis.precision import STRAINS, ZonePrecision
from pcstrain._atomic import atomic_open

ZONE_COLUMNS = ("frame", "zone", "e_axial", "e_circ", "e_radial", "e_vol", "e_axial_gauge", "n_points")
#: After ZONE_COLUMNS: the zone's displacement-fit strains (what E_sec and nu use) and the fit's residual.
FIT_COLUMNS = ("e_radial_fit", "e_axial_fit", "fit_rms_mm")


def _fmt(v: float) -> str:
    return f"{v:.9g}" if np.isfinite(v) else ""


def write_zones_csv(path: str | os.PathLike, zones: dict[str, ZoneStrains],
                    moduli: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """One row per frame and zone; with ``moduli`` (E_sec in kPa, nu per zone) also ``E_sec_mpa,nu``.

    A value that does not exist (a global row's circumferential strain, E_sec at frame 0)
    is left empty. ``n_points`` is the size of the zone's fixed material set (empty for
    the apparatus' global row); the fit columns are empty for the global row.
    """
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(ZONE_COLUMNS) + list(FIT_COLUMNS) + (["E_sec_mpa", "nu"] if moduli else []))
        for k in range(len(next(iter(zones.values())).axial)):
            for name, z in zones.items():
                row = [k, name] + [_fmt(v[k]) for v in (z.axial, z.circumferential, z.radial, z.volumetric,
                                                         z.axial_gauge)]
                row.append(int(z.n_points[k]) if z.members is not None else "")
                row += [_fmt(v[k]) if v is not None else "" for v in (z.radial_fit, z.axial_fit, z.fit_rms_mm)]
                if moduli:
                    E, nu = moduli[name]
                    row += [_fmt(E[k] / 1000.0), _fmt(nu[k])]
                w.writerow(row)


def write_table1_csv(path: str | os.PathLike, rows: list[dict], e_level: float, nu_level: float) -> None:
    """The rows of :func:`pcstrain.analysis.triaxial.table1`, the strain levels in the column names."""
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["zone", f"E_sec_mpa_at_{e_level:g}", "E_scatter_pct", f"nu_at_{nu_level:g}"])
        for r in rows:
            w.writerow([r["zone"], _fmt(r["E_sec_mpa"]), _fmt(r["E_scatter_pct"]), _fmt(r["nu"])])


def write_precision_csv(path: str | os.PathLike, report: list[ZonePrecision]) -> None:
    """Per zone: point scatter (mm) and each strain's scatter, raw and after the moving average."""
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["zone", "n_points", "point_mm", "point_mm_averaged"]
                   + [f"{c}{s}" for c in STRAINS for s in ("", "_averaged")])
        for p in report:
            w.writerow([p.zone, p.n_points, _fmt(p.point_mm), _fmt(p.point_mm_averaged)]
                       + [_fmt(d[c]) for c in STRAINS for d in (p.strain, p.strain_averaged)])


def write_point_precision_csv(path: str | os.PathLike, ids: np.ndarray, raw: np.ndarray, averaged: np.ndarray) -> None:
    """``id,precision_mm,precision_mm_averaged``: each point's 3-D scatter over a static series."""
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "precision_mm", "precision_mm_averaged"])
        for i, a, b in zip(ids, raw, averaged):
            w.writerow([int(i), _fmt(a), _fmt(b)])
