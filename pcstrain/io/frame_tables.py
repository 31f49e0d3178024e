"""Per-frame measurements of the loading apparatus, in: deviator stress, ram travel and cell volume."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.errors import InputError
from pcstrain.io.tables import per_frame, read_columns, read_table

#: The global-measurement columns a triaxial apparatus logs (either or both).
GLOBAL_COLUMNS = ("ram_mm", "dvol_mm3")


def read_stress_csv(path: str | os.PathLike, n_frames: int, column: str | None = None) -> np.ndarray:
    """Deviator stress by frame from a CSV with a ``frame`` column.

    Parameters
    ----------
    path : path-like
    n_frames : int
        Frames of the strain series: each needs a stress value.
    column : str, optional
        The stress column; by default the first column other than ``frame``.

    Returns
    -------
    (n_frames,) float64 ndarray
        In the file's unit (kPa in the project's reports).

    Raises
    ------
    InputError
        On a missing file or column, a non-numeric value or a frame without a stress.
    """
    frames, stress = read_columns(path, "frame", column)
    return per_frame(path, frames, stress, n_frames, "stress")


def read_global_csv(path: str | os.PathLike, n_frames: int) -> dict[str, np.ndarray]:
    """The apparatus' ram travel and volume change per frame from a CSV ``frame`` plus ``ram_mm`` and/or ``dvol_mm3``.

    Parameters
    ----------
    path : path-like
        Every frame of the image series needs a row.
    n_frames : int
        Frames of the image series.

    Returns
    -------
    dict
        ``ram_mm`` (mm) and ``dvol_mm3`` (mm³), each (n_frames,); a column the CSV lacks is all NaN.

    Raises
    ------
    InputError
        On a missing file, frame or column, or a non-numeric value.
    """
    import pandas as pd

    df = read_table(path, "global-measurement")
    have = [c for c in GLOBAL_COLUMNS if c in df.columns]
    if "frame" not in df.columns or not have:
        raise InputError(f"{path}: need a frame column and at least one of {', '.join(GLOBAL_COLUMNS)}")
    values = {}
    for c in ("frame", *have):
        col = pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        bad = ~np.isfinite(col)
        if bad.any():
            raise InputError(f"{path}: line {int(np.flatnonzero(bad)[0]) + 2}: {c} must be a number")
        values[c] = col
    frames = values["frame"]
    if np.any(frames != np.round(frames)):
        raise InputError(f"{path}: frame must be a whole number")
    out = {c: np.full(n_frames, np.nan) for c in GLOBAL_COLUMNS}
    for c in have:
        out[c] = per_frame(path, frames, values[c], n_frames, c)
    return out
