"""strain.csv: per point and frame, the contract's columns; lost points have empty strains. Written and read."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.analysis.strain import COLUMNS, StrainField
from pcstrain.errors import InputError
from pcstrain._atomic import atomic_open
from pcstrain.io.tables import long_form, numeric, read_table, require

def write_strain_csv(field: StrainField, path: str | os.PathLike, sigmas: dict[str, np.ndarray] | None = None
                     ) -> None:
    """Write ``frame,id,X,Y,Z,<strains>`` for every point and frame, atomically; lost points have empty values.

    Parameters
    ----------
    field : StrainField
        Its :attr:`~pcstrain.analysis.strain.StrainField.columns` are the strain columns.
    path : path-like
    sigmas : dict of str to (F, N) ndarray, optional
        Standard deviations by strain column, written after the strains as ``sigma_<column>``.
    """
    import pandas as pd

    F, N = field.valid.shape
    pos = field.positions.reshape(-1, 3)
    data = {"frame": np.repeat(np.arange(F), N), "id": np.tile(field.ids, F),
            "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}
    for name in field.columns:
        data[name] = field[name].ravel()
    for name, value in (sigmas or {}).items():
        data[f"sigma_{name}"] = value.ravel()
    with atomic_open(path, "w", newline="") as fh:
        pd.DataFrame(data).to_csv(fh, index=False, float_format="%.9g", na_rep="")


def read_strain_csv(path: str | os.PathLike, surface: str | None = None
                    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Read a strain.csv written by ``pcstrain strain`` (or any tool writing its columns).

    Parameters
    ----------
    path : path of the CSV (``frame,id,X,Y,Z,`` then the surface's strain columns).
    surface : "plane" or "cylinder": which strain columns are required; None takes the
        surface whose columns the file has.

    Returns
    -------
    ids : (N,) int64, the ids of frame 0
    positions : (F, N, 3) mm, NaN where a point is lost
    strains : dict of (F, N) arrays by column name, NaN where a point has no strain

    Raises
    ------
    InputError
        On a missing file or column, a non-numeric value, an id not in frame 0, a duplicate
        row or a missing frame.
    """
    df = read_table(path, "strain")
    if surface is None:
        surface = next((name for name, cols in COLUMNS.items() if set(cols) <= set(df.columns)), "plane")
    need = ("frame", "id", "X", "Y", "Z") + COLUMNS[surface]
    require(df, need, path, f"a {surface} strain.csv has {','.join(need)}")
    if df.empty:
        raise InputError(f"{path}: no data rows")
    cols = {name: numeric(df, name, path, integer=name in ("frame", "id"), blank=True) for name in need}
    frames, ids = cols["frame"], cols["id"]
    ref_ids, index, n_frames = long_form(frames, ids, path)
    pos = np.full((n_frames, len(ref_ids), 3), np.nan)
    pos[frames, index] = np.column_stack([cols[c] for c in "XYZ"])
    strains = {}
    for name in COLUMNS[surface]:
        arr = np.full((n_frames, len(ref_ids)), np.nan)
        arr[frames, index] = cols[name]
        strains[name] = arr
    return ref_ids, pos, strains
