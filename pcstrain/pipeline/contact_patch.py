"""The contact-patch analysis as a run: a plane strain.csv in, sections, peaks, maps and force fits out."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pcstrain.errors import InputError

#: Files a run writes into its folder (besides ``maps/`` and the plots).
FILES = ("sections.csv", "peaks.csv", "contact_patch.json")


def run_contact_patch(strain: Path, output: Path, band: tuple[float, float], *, force: Path | None = None,
                      smooth: int = 5, centre: np.ndarray | None = None) -> dict:
    """The tyre paper's contact-patch figures and tables from a plane strain.csv.

    Parameters
    ----------
    strain : Path
        A plane strain.csv (``e_xx``/``e_yy``).
    output : Path
        The folder: ``sections.csv``, ``peaks.csv``, ``contact_patch.json``, ``maps/``
        (every load on one colour scale per component), ``section_<c>.png`` and with
        ``force`` ``force_vs_<c>_peak.png``.
    band : (float, float)
        Lateral band of the sections, mm from the patch centre.
    force : Path, optional
        CSV ``frame,force[,deflection_mm]``: force correlation, and the vertical stiffness
        with deflections.
    smooth : int
        Moving-average window along the sections, points.
    centre : (3,) ndarray, optional
        The patch centre in the calibration's frame (default: the reference centroid).

    Returns
    -------
    dict
        contact_patch.json's content, plus ``frames``, ``components`` and ``n_peaks``.

    Raises
    ------
    InputError
        On a bad band or window, or a strain.csv without plane strains.
    """
    import pandas as pd

    from pcstrain._atomic import make_folder
    from pcstrain.analysis.contact_patch import analyse_sections, force_correlation, patch_coordinates, vertical_stiffness
    from pcstrain.io.jsonio import write_json
    from pcstrain.io.patch_tables import write_peaks_csv, write_sections_csv
    from pcstrain.io.strain_table import read_strain_csv
    from pcstrain.io.tables import read_columns
    from pcstrain.render.plots import field_map, load_plot, section_plot

    y0, y1 = band
    if not y0 < y1:
        raise InputError(f"`band` {y0:g}:{y1:g}: expected Y0 < Y1 (mm)")
    if smooth < 1:
        raise InputError(f"`smooth` {smooth}: must be at least 1")
    ids, positions, strains = read_strain_csv(strain)
    comps = [c for c in ("e_xx", "e_yy") if c in strains]
    if not comps:
        raise InputError(f"{strain}: no e_xx or e_yy column (contact-patch needs a plane strain.csv)")
    coords = patch_coordinates(positions[0], centre)
    results = {c: analyse_sections(coords, strains[c], (y0, y1), c, smooth) for c in comps}
    F = positions.shape[0]
    frames = np.arange(F)
    fit, stiffness = {}, None
    if force is not None:
        fk, fv = read_columns(force, "frame")
        for c, res in results.items():
            for what, values in (("at_origin", res.at_origin), ("peak", res.peak_value)):
                corr = force_correlation(values, frames, fv, fk)
                fit[f"{c}_{what}"] = {"slope": corr.slope, "intercept": corr.intercept, "r2": corr.r2, "n": corr.n}
        if "deflection_mm" in pd.read_csv(force, nrows=0).columns:
            dk, dv = read_columns(force, "frame", "deflection_mm")
            stiffness = vertical_stiffness(fv, dv, float(np.min(dv)), float(np.max(dv)))
    make_folder(output / "maps")
    write_sections_csv(output / "sections.csv", results, ids)
    write_peaks_csv(output / "peaks.csv", results)
    for c, res in results.items():
        limits = tuple(np.nanpercentile(strains[c][1:], [1, 99])) if F > 1 else None
        for k in range(1, F):  # every load on the same colour scale, so the maps compare
            field_map(coords[:, 0], coords[:, 1], strains[c][k], output / "maps" / f"{c}_{k:02d}.png", c, limits,
                      f"frame {k}", "longitudinal (mm)", "lateral (mm)")
        section_plot({f"frame {k}": res.sections[k] for k in range(1, F)}, output / f"section_{c}.png", c,
                     {f"frame {k}": res.peaks[k] for k in range(1, F)},
                     f"{smooth}-point moving average, lateral band {y0:g}..{y1:g} mm")
        if force is not None:
            f = fit[f"{c}_peak"]
            _, i, j = np.intersect1d(frames, fk.astype(int), return_indices=True)
            load_plot(res.peak_value[i], fv[j], f["slope"], f["intercept"], f["r2"],
                      output / f"force_vs_{c}_peak.png", f"peak {c}", "force")
    summary = {"band_mm": [y0, y1], "smooth_points": smooth,
               "at_origin": {c: r.at_origin.tolist() for c, r in results.items()},
               "peak": {c: r.peak_value.tolist() for c, r in results.items()},
               "force_correlation": fit, "vertical_stiffness_per_mm": stiffness}
    write_json(summary, output / "contact_patch.json")
    return {**summary, "frames": F, "components": comps,
            "n_peaks": sum(len(p) for r in results.values() for p in r.peaks)}
