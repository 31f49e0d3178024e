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
    with atomic_open(path, "wb") as fh:
        fh.write(points_csv_header(pair is not None))
        for k in range(series.n_frames):  # a frame at a time: memory does not grow with the series
            fh.write(points_csv_rows(k, series.ids, series.positions[k], series.quality[k], series.valid[k], pair))


#: The long-form points.csv columns, in order (a 360-degree rig's ``pair`` column follows ``valid``).
POINTS_COLUMNS = ("frame", "id", "X", "Y", "Z", "zncc", "valid")


def points_csv_header(pair: bool = False) -> bytes:
    """The header line of points.csv (with the ``pair`` column for a 360-degree rig)."""
    return (",".join(POINTS_COLUMNS + (("pair",) if pair else ())) + "\n").encode()


def points_csv_rows(frame: int, ids: np.ndarray, positions: np.ndarray, quality: np.ndarray, valid: np.ndarray,
                    pair: np.ndarray | None = None) -> bytes:
    """One frame's rows of points.csv: integers as they are, floats as ``%.6f``, NaN as empty.

    Byte for byte what ``printf("%.6f")`` gives (as pandas' ``to_csv(float_format="%.6f")``
    did), in one format of the whole block rather than one Python call per value.

    Parameters
    ----------
    frame : int
    ids : (N,) int ndarray
    positions : (N, 3) ndarray
        NaN where a point is invalid (as :class:`~pcstrain.points.PointSeries` holds them).
    quality : (N,) ndarray
    valid : (N,) bool ndarray
    pair : (N,) int ndarray, optional

    Returns
    -------
    bytes
        ``N`` lines, each ending in ``\\n``.
    """
    n = len(ids)
    columns = [np.full(n, frame, np.int64), np.asarray(ids, np.int64), *(positions[:, i] for i in range(3)),
               np.asarray(quality, float), np.asarray(valid, np.int64)]
    if pair is not None:
        columns.append(np.asarray(pair, np.int64))
    row = ",".join("%.6f" if c.dtype.kind == "f" else "%d" for c in columns) + "\n"
    # One C-level format of the whole block over its values row by row (integers as Python ints, so that
    # every int64 stays exact); NaN (lost) values become empty.
    table = np.empty((n, len(columns)), object)
    for j, c in enumerate(columns):
        table[:, j] = c.tolist()
    return ((row * n) % tuple(table.ravel().tolist())).replace("nan", "").encode()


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
