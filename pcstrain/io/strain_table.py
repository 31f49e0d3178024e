"""strain.csv: per point and frame, the contract's columns; lost points have empty strains."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.analysis.strain import StrainField
from pcstrain.io.atomic import atomic_open

COLUMNS = {"plane": ("e_xx", "e_yy", "e_xy"), "cylinder": ("e_axial", "e_circ", "e_radial")}


def write_strain_csv(field: StrainField, valid: np.ndarray, path: str | os.PathLike) -> None:
    """Write ``frame,id,X,Y,Z,<strains>`` for every point and frame, atomically."""
    import pandas as pd

    F, N = valid.shape
    pos = np.where(valid[..., None], field.positions, np.nan).reshape(-1, 3)
    data = {"frame": np.repeat(np.arange(F), N), "id": np.tile(field.ids, F),
            "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}
    for name in COLUMNS[field.surface]:
        data[name] = field[name].ravel()
    with atomic_open(path, "w", newline="") as fh:
        pd.DataFrame(data).to_csv(fh, index=False, float_format="%.9g", na_rep="")


def read_strain_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """A strain.csv back as arrays over (frame, point).

    Returns
    -------
    ids : (N,) ndarray
        Point ids in ascending order.
    positions : (F, N, 3) ndarray
        X, Y, Z per frame (NaN where the point has no row or no position).
    strains : dict
        Each strain column of the file as an (F, N) array (NaN where empty).

    Raises
    ------
    InputError
        When the file is missing, not a CSV, or lacks frame, id, X, Y, Z or every strain column.
    """
    import pandas as pd

    from pathlib import Path

    from pcstrain.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError):
        raise InputError(f"{path}: not a CSV file") from None
    for col in ("frame", "id", "X", "Y", "Z"):
        if col not in df.columns:
            raise InputError(f"{path}: missing column {col}")
    names = [c for group in COLUMNS.values() for c in group if c in df.columns]
    if not names:
        raise InputError(f"{path}: no strain columns ({', '.join(COLUMNS['plane'])} or {', '.join(COLUMNS['cylinder'])})")
    cols = {c: pd.to_numeric(df[c], errors="coerce").to_numpy(float) for c in ("frame", "id", "X", "Y", "Z", *names)}
    key = np.column_stack([cols["frame"], cols["id"]])
    bad = ~np.all(np.isfinite(key), axis=1) | np.any(key != np.round(key), axis=1) | (cols["frame"] < 0)
    if bad.any():
        raise InputError(f"{path}: line {int(np.flatnonzero(bad)[0]) + 2}: frame and id must be whole numbers")
    frame = cols["frame"].astype(int)
    ids, col = np.unique(cols["id"].astype(np.int64), return_inverse=True)
    F = int(frame.max()) + 1
    positions = np.full((F, len(ids), 3), np.nan)
    positions[frame, col] = np.column_stack([cols["X"], cols["Y"], cols["Z"]])
    strains = {}
    for name in names:
        strains[name] = np.full((F, len(ids)), np.nan)
        strains[name][frame, col] = cols[name]
    return ids, positions, strains
