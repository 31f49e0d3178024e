"""The triaxial analysis as a run: a cylinder strain.csv in, zones.csv and its Table 1, plot and precision out."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pcstrain.errors import InputError


def sibling(output: Path, suffix: str) -> Path:
    """A file written beside zones.csv: ``STEM_SUFFIX``."""
    return output.with_name(f"{output.stem}_{suffix}")


def outputs(output: Path, stress: bool, static: bool) -> list[Path]:
    """Every file a run writes beside ``output`` (zones.csv), for the output checks before it starts."""
    names = (["table1.csv", "modulus.png"] if stress else []) + (["precision.csv", "point_precision.csv"]
                                                                  if static else [])
    return [sibling(output, n) for n in names]


def run_triaxial(strain: Path, output: Path, *, zones: str | None = None, stress: Path | None = None,
                 apparatus: Path | None = None, height: float | None = None, measure: str = "stretch",
                 smooth: int = 1, static: bool = False, e_at: float = 1e-4, nu_at: float = 5e-4) -> dict:
    """Zone strains of a cylinder strain.csv, written as zones.csv and, as asked, the files beside it.

    Parameters
    ----------
    strain : Path
        A cylinder strain.csv.
    output : Path
        zones.csv; with ``stress`` also ``STEM_table1.csv`` and ``STEM_modulus.png``, with
        ``static`` ``STEM_precision.csv`` and ``STEM_point_precision.csv``.
    zones : str, optional
        ``NAME=A:B,...`` height fractions (default H and H/3).
    stress : Path, optional
        CSV ``frame,q_kpa``: E_sec and nu.
    apparatus : Path, optional
        CSV ``frame,ram_mm[,dvol_mm3]``: rows ``zone=global``; needs ``height``.
    height : float, optional
        The specimen's initial height, mm.
    measure : str
        The strain measure strain.csv was written with.
    smooth : int
        Odd moving-average window over frames (a static series keeps its raw scatter; the
        window is then the precision report's, 5 when 1).
    static : bool
        Write the stationary test's precision reports.
    e_at, nu_at : float
        Axial strains of Table 1's E_sec and nu.

    Returns
    -------
    dict of str to ZoneStrains
        By zone name.

    Raises
    ------
    InputError
        On a bad window, a missing height, or a file that cannot be read.
    """
    from pcstrain.analysis.cylinder import parse_zones, zone_strains_of
    from pcstrain.analysis.smoothing import smooth_frames
    from pcstrain.io.frame_tables import read_stress_csv
    from pcstrain.io.strain_table import read_strain_csv

    if smooth < 1 or smooth % 2 == 0:
        raise InputError(f"`smooth` {smooth}: the window must be an odd number of frames (a centred average)")
    if apparatus is not None and (height is None or not height > 0):
        raise InputError("`global` needs `height` (the specimen's initial height in mm, > 0)")
    table = parse_zones(zones) if zones is not None else None
    ids, pos, e = read_strain_csv(strain, "cylinder")
    n_frames = len(pos)
    stress_kpa = read_stress_csv(stress, n_frames) if stress is not None else None
    if smooth > 1 and not static:  # a static series keeps its raw scatter: the window is the report's
        pos = smooth_frames(pos, smooth)
        e = {k: smooth_frames(v, smooth) for k, v in e.items()}
    result = zone_strains_of(pos, e["e_axial"], e["e_circ"], e["e_radial"], measure, table)
    if apparatus is not None:
        from pcstrain.analysis.triaxial import global_strains
        from pcstrain.io.frame_tables import read_global_csv
        from pcstrain.mesh.surfaces import fit_cylinder

        ok = np.all(np.isfinite(pos[0]), axis=1)
        ram = read_global_csv(apparatus, n_frames)
        result["global"] = global_strains(ram["ram_mm"], ram["dvol_mm3"], height, fit_cylinder(pos[0][ok]).radius)
    precision = None
    if static:  # computed before anything is written, so a refused report leaves no zones.csv either
        from pcstrain.analysis.precision import point_precision, static_precision

        window = smooth if smooth > 1 else 5
        precision = (static_precision(pos, {k: v for k, v in result.items() if k != "global"}, window),
                     point_precision(pos, window))
    _write_zones(output, result, stress_kpa, e_at, nu_at)
    if precision is not None:
        from pcstrain.io.zone_table import write_point_precision_csv, write_precision_csv

        write_precision_csv(sibling(output, "precision.csv"), precision[0])
        write_point_precision_csv(sibling(output, "point_precision.csv"), ids, *precision[1])
    return result


def _write_zones(output: Path, result: dict, stress_kpa, e_at: float, nu_at: float) -> None:
    """zones.csv, and with stress the Table-1 CSV and the E_sec plot beside it."""
    from pcstrain.io.zone_table import write_table1_csv, write_zones_csv

    if stress_kpa is None:
        write_zones_csv(output, result)
        return
    from pcstrain.analysis.triaxial import modulus_scatter, moduli, table1
    from pcstrain.render.plots import modulus_plot

    mod = moduli(result, stress_kpa)
    write_zones_csv(output, result, mod)
    write_table1_csv(sibling(output, "table1.csv"), table1(result, stress_kpa, e_at, nu_at), e_at, nu_at)
    modulus_plot({k: z.axial for k, z in result.items()}, {k: m[0] for k, m in mod.items()},
                 sibling(output, "modulus.png"), {k: modulus_scatter(z) for k, z in result.items()})
