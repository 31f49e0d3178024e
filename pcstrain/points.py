"""A time series of 3-D point clouds with stable point ids: what every strain stage consumes.

Frame 0 is the reference. A point that is lost in a frame is flagged invalid there
and its position is NaN; it is never filled in. Sources: ``points.csv`` (long form
``frame,id,X,Y,Z,zncc,valid``), the project's HDF5 series file, or plain arrays.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError
from pcstrain._atomic import atomic_open, atomic_path

POINTS_COLUMNS = ("frame", "id", "X", "Y", "Z", "zncc", "valid")


@dataclass
class PointSeries:
    """Positions (F, N, 3) in mm for N stable ids over F frames.

    Attributes
    ----------
    ids : (N,) int64
    positions : (F, N, 3) float64, NaN where invalid
    valid : (F, N) bool
    quality : (F, N) float64, e.g. ZNCC (NaN where unknown)
    """

    ids: np.ndarray
    positions: np.ndarray
    valid: np.ndarray
    quality: np.ndarray

    @classmethod
    def from_arrays(cls, positions: np.ndarray, ids: np.ndarray | None = None, valid: np.ndarray | None = None,
                    quality: np.ndarray | None = None) -> "PointSeries":
        """Build a series; validity defaults to "position is finite", and invalid positions become NaN."""
        pos = np.array(positions, dtype=float)
        if pos.ndim == 2:
            pos = pos[None]
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InputError(f"positions must be (frames, points, 3), got shape {np.shape(positions)}")
        F, N, _ = pos.shape
        ids = np.arange(N, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        if ids.shape != (N,) or len(np.unique(ids)) != N:
            raise InputError(f"ids must be {N} distinct integers")
        finite = np.all(np.isfinite(pos), axis=2)
        valid = finite if valid is None else (np.asarray(valid, bool) & finite)
        if valid.shape != (F, N):
            raise InputError(f"valid must have shape ({F}, {N}), got {np.shape(valid)}")
        pos[~valid] = np.nan
        q = np.full((F, N), np.nan) if quality is None else np.array(quality, float).reshape(F, N)
        q[~valid] = np.nan
        return cls(ids, pos, valid, q)

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_points(self) -> int:
        return self.positions.shape[1]

    @property
    def reference(self) -> np.ndarray:
        return self.positions[0]

    def displacements(self) -> np.ndarray:
        """(F, N, 3) displacement from frame 0, NaN where either end is invalid."""
        return self.positions - self.positions[0]


def read_points_csv(path: str | os.PathLike) -> PointSeries:
    """Read the long-form ``points.csv`` of ``pcstrain reconstruct`` (or any tool that writes it).

    Ids absent from a frame are invalid there; ids not present in frame 0 are an error,
    since strain is measured from frame 0.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such points file")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: empty file") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a CSV file ({str(exc).splitlines()[0]})") from None
    missing = [c for c in ("frame", "id", "X", "Y", "Z") if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]} (need frame,id,X,Y,Z[,zncc,valid])")
    if df.empty:
        raise InputError(f"{path}: no data rows")

    def numeric(name: str, integer: bool = False) -> np.ndarray:
        col = pd.to_numeric(df[name], errors="coerce")
        bad = col.isna() & df[name].notna()
        if integer:
            bad |= col.isna() | (col != np.round(col))
        if bad.any():
            line = int(np.flatnonzero(bad.to_numpy())[0]) + 2
            raise InputError(f"{path}: line {line}: {name} is not {'an integer' if integer else 'a number'} ({df[name].iloc[line - 2]!r})")
        return col.to_numpy(np.int64) if integer else col.to_numpy(float)  # ids stay exact (no float trip)

    frames = numeric("frame", integer=True)
    ids = numeric("id", integer=True)
    xyz = np.column_stack([numeric(c) for c in "XYZ"])
    zncc = numeric("zncc") if "zncc" in df.columns else np.full(len(df), np.nan)
    if "valid" in df.columns:
        v = numeric("valid")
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
    if frames.min() != 0:
        raise InputError(f"{path}: no frame 0 (the reference)")
    ref_ids = np.unique(ids[frames == 0])
    unknown = ~np.isin(ids, ref_ids)
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise InputError(f"{path}: frame {frames[k]}: id {ids[k]} is not in frame 0")
    n_frames = int(frames.max()) + 1
    present = np.unique(frames)
    if len(present) != n_frames:
        gap = int(np.setdiff1d(np.arange(n_frames), present)[0])
        raise InputError(f"{path}: frame {gap} is missing")
    index = np.searchsorted(ref_ids, ids)
    key = frames * len(ref_ids) + index
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if dup.size:
        k = order[dup[0] + 1]
        raise InputError(f"{path}: frame {frames[k]}: id {ids[k]} appears twice")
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


def read_series(path: str | os.PathLike) -> PointSeries:
    """Read points.csv or a pcstrain HDF5 series, by extension."""
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return read_series_h5(path)
    return read_points_csv(path)
