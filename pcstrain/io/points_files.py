"""points.csv (long form ``frame,id,X,Y,Z,zncc,valid``) and the project's HDF5 series file, in and out."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain._atomic import atomic_open, atomic_path
from pcstrain.errors import InputError
from pcstrain.io.tables import long_form, numeric, read_table
from pcstrain.points import PointSeries


def read_points_csv(path: str | os.PathLike) -> PointSeries:
    """Read the long-form ``points.csv`` of ``pcstrain reconstruct`` (or any tool that writes it).

    Ids absent from a frame are invalid there; ids not present in frame 0 are an error,
    since strain is measured from frame 0.
    """
    df = read_table(path, "points", need=("frame", "id", "X", "Y", "Z"), hint="need frame,id,X,Y,Z[,zncc,valid]")
    if df.empty:
        raise InputError(f"{path}: no data rows")
    frames = numeric(df, "frame", path, integer=True)
    ids = numeric(df, "id", path, integer=True)  # ids stay exact (no float trip)
    xyz = np.column_stack([numeric(df, c, path, blank=True, finite=False) for c in "XYZ"])
    zncc = numeric(df, "zncc", path, blank=True, finite=False) if "zncc" in df.columns else np.full(len(df), np.nan)
    if "valid" in df.columns:
        v = numeric(df, "valid", path, blank=True, finite=False)
        if not np.all(np.isin(v, (0, 1))):
            line = int(np.flatnonzero(~np.isin(v, (0, 1)))[0]) + 2
            raise InputError(f"{path}: line {line}: valid must be 0 or 1")
        valid = v == 1
    else:
        valid = np.ones(len(df), bool)
    bad = valid & ~np.all(np.isfinite(xyz), axis=1)
    if bad.any():
        line = int(np.flatnonzero(bad)[0]) + 2
        raise InputError(f"{path}: line {line}: point marked valid has a missing, NaN or Inf coordinate")
    ref_ids, index, n_frames = long_form(frames, ids, path)
    pos = np.full((n_frames, len(ref_ids), 3), np.nan)
    val = np.zeros((n_frames, len(ref_ids)), bool)
    q = np.full((n_frames, len(ref_ids)), np.nan)
    pos[frames, index] = xyz
    val[frames, index] = valid
    q[frames, index] = zncc
    return PointSeries.from_arrays(pos, ref_ids, val, q)


def write_points_csv(series: PointSeries, path: str | os.PathLike, pair: np.ndarray | None = None) -> None:
    """Write the long-form points.csv atomically; invalid points have empty values and valid 0.

    Parameters
    ----------
    series : PointSeries
    path : path-like
    pair : (N,) int array, optional
        The stereo pair that reconstructed each point (a 360-degree rig): written as a
        ``pair`` column after ``valid``.
    """
    import pandas as pd

    F, N = series.valid.shape
    step = max(1, 500_000 // max(N, 1))  # frames per block of rows: memory does not grow with the series
    with atomic_open(path, "w", newline="") as fh:
        for a in range(0, F, step):
            b = min(F, a + step)
            pos = series.positions[a:b].reshape(-1, 3)
            df = pd.DataFrame({"frame": np.repeat(np.arange(a, b), N), "id": np.tile(series.ids, b - a),
                               "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2], "zncc": series.quality[a:b].ravel(),
                               "valid": series.valid[a:b].ravel().astype(int)})
            if pair is not None:
                df["pair"] = np.tile(np.asarray(pair, dtype=np.int64), b - a)
            df.to_csv(fh, index=False, header=a == 0, float_format="%.6f", na_rep="")


def write_series_h5(series: PointSeries, path: str | os.PathLike, **extra: np.ndarray) -> None:
    """The project's own series file (HDF5): positions, validity, quality, ids, plus extra arrays."""
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            fill_series_h5(h5, series, **extra)


def fill_series_h5(h5, series: PointSeries, **extra: np.ndarray) -> None:
    """Write the series' arrays into an open HDF5 file (for writers that add arrays of their own)."""
    h5.attrs["format"] = "pcstrain-series-1"
    h5.attrs["units"] = "mm"
    h5["ids"] = series.ids
    h5.create_dataset("positions", data=series.positions, compression="gzip", shuffle=True)
    h5["valid"] = series.valid
    h5.create_dataset("quality", data=series.quality, compression="gzip")
    for name, arr in extra.items():
        h5.create_dataset(name, data=arr, compression="gzip")


def read_series_h5(path: str | os.PathLike) -> PointSeries:
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such series file")
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("format") != "pcstrain-series-1":
                raise InputError(f"{path}: not a pcstrain series file")
            return PointSeries.from_arrays(h5["positions"][...], h5["ids"][...], h5["valid"][...], h5["quality"][...])
    except OSError as exc:
        raise InputError(f"{path}: unreadable HDF5 file ({exc})") from None


def read_displacement_covariance(path: str | os.PathLike) -> np.ndarray | None:
    """The per-point displacement covariance (F, N, 3, 3, mm^2) of a series file, if it has one.

    Parameters
    ----------
    path : path-like
        A series.h5 (subset-DIC reconstructions store it) or points.csv (which has none).

    Returns
    -------
    ndarray or None
        None for a CSV, or a series without uncertainties (PTV-only, or an older file).
    """
    import h5py

    path = Path(path)
    if path.suffix.lower() not in (".h5", ".hdf5"):
        return None
    try:
        with h5py.File(path, "r") as h5:
            return h5["displacement_covariance"][...] if "displacement_covariance" in h5 else None
    except OSError as exc:
        raise InputError(f"{path}: unreadable HDF5 file ({exc})") from None


def read_series(path: str | os.PathLike) -> PointSeries:
    """Read points.csv or a pcstrain HDF5 series, by extension."""
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return read_series_h5(path)
    return read_points_csv(path)
