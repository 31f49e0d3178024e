"""strain.csv: per point and frame, the contract's columns; lost points have empty strains. Written and read."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.analysis.strain import StrainField
from pcstrain.errors import InputError
from pcstrain._atomic import atomic_open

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
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such strain file")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError):
        raise InputError(f"{path}: not a CSV file") from None
    if surface is None:
        surface = next((name for name, cols in COLUMNS.items() if set(cols) <= set(df.columns)), "plane")
    need = ("frame", "id", "X", "Y", "Z") + COLUMNS[surface]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]} (a {surface} strain.csv has {','.join(need)})")
    if df.empty:
        raise InputError(f"{path}: no data rows")
    cols = {}
    for name in need:
        col = pd.to_numeric(df[name], errors="coerce")
        bad = (col.isna() & df[name].notna()) | ~np.isfinite(col.fillna(0.0))
        if name in ("frame", "id"):
            bad |= col.isna() | (col != np.round(col))
        if bad.any():
            line = int(np.flatnonzero(bad.to_numpy())[0]) + 2
            raise InputError(f"{path}: line {line}: {name} is not a {'whole ' if name in ('frame', 'id') else ''}"
                             f"number ({df[name].iloc[line - 2]!r})")
        cols[name] = col.to_numpy(float)
    frames, ids = cols["frame"].astype(np.int64), cols["id"].astype(np.int64)
    if frames.min() != 0:
        raise InputError(f"{path}: no frame 0 (the reference)")
    ref_ids = np.unique(ids[frames == 0])
    unknown = ~np.isin(ids, ref_ids)
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise InputError(f"{path}: line {k + 2}: id {ids[k]} is not in frame 0")
    n_frames = int(frames.max()) + 1
    gap = np.setdiff1d(np.arange(n_frames), frames)
    if gap.size:
        raise InputError(f"{path}: frame {int(gap[0])} is missing")
    index = np.searchsorted(ref_ids, ids)
    key = frames * len(ref_ids) + index
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if (counts > 1).any():
        k = int(first[np.flatnonzero(counts > 1)[0]])
        raise InputError(f"{path}: frame {frames[k]}: id {ids[k]} appears twice")
    pos = np.full((n_frames, len(ref_ids), 3), np.nan)
    pos[frames, index] = np.column_stack([cols[c] for c in "XYZ"])
    strains = {}
    for name in COLUMNS[surface]:
        arr = np.full((n_frames, len(ref_ids)), np.nan)
        arr[frames, index] = cols[name]
        strains[name] = arr
    return ref_ids, pos, strains
