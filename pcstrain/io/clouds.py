"""Point clouds from files: PLY/PCD (open3d), plain XYZ CSV, or one frame of points.csv."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError
from pcstrain._atomic import atomic_write


def is_points_series(path: str | os.PathLike) -> bool:
    """True when ``path`` is a CSV with a ``frame`` column (a points.csv series)."""
    path = Path(path)
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    with open(path, errors="replace") as fh:
        header = fh.readline()
    return "frame" in [c.strip().lower() for c in header.split(",")]


def read_cloud(path: str | os.PathLike, frame: int = 0) -> np.ndarray:
    """(N, 3) points; invalid rows of a points.csv frame come back as NaN."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such point-cloud file")
    ext = path.suffix.lower()
    if ext in (".ply", ".pcd", ".xyz", ".pts"):
        from pcstrain.cad.o3d import open3d

        pc = open3d().io.read_point_cloud(str(path))
        pts = np.asarray(pc.points, float)
        if len(pts) == 0:
            raise InputError(f"{path}: no points in this file")
        return pts
    if ext == ".csv":
        import pandas as pd

        try:
            df = pd.read_csv(path, skipinitialspace=True)
        except (pd.errors.EmptyDataError, pd.errors.ParserError):
            raise InputError(f"{path}: not a CSV file") from None
        if "frame" in df.columns:
            from pcstrain.io.points_files import read_points_csv

            series = read_points_csv(path)
            if not 0 <= frame < series.n_frames:
                raise InputError(f"{path}: no frame {frame} (the file has {series.n_frames})")
            return series.positions[frame]
        cols = {c.lower(): c for c in df.columns}
        if not all(k in cols for k in "xyz"):
            raise InputError(f"{path}: needs X, Y, Z columns")
        pts = df[[cols["x"], cols["y"], cols["z"]]].apply(pd.to_numeric, errors="coerce").to_numpy(float)
        if len(pts) == 0:
            raise InputError(f"{path}: no points in this file")
        return pts
    raise InputError(f"{path}: unknown point-cloud format {ext!r} (use PLY, PCD or CSV)")


def write_ply(points: np.ndarray, fields: dict[str, np.ndarray], path: str | os.PathLike) -> None:
    """A binary PLY point cloud with extra per-point properties (e.g. ``id``), atomically (see :func:`ply_bytes`).

    Raises
    ------
    InputError
        When an integer field does not fit a 32-bit PLY ``int``.
    """
    try:
        data = ply_bytes(points, fields)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    atomic_write(path, data)


def ply_bytes(points: np.ndarray, fields: dict[str, np.ndarray]) -> bytes:
    """A binary PLY point cloud with extra per-point properties, as the bytes of its file.

    Integer fields are written as PLY ``int`` (exact), float fields as ``double`` (a field of
    three components per point as ``NAME_x``, ``NAME_y``, ``NAME_z``); readers
    that know only x, y, z (open3d, MeshLab, CloudCompare) skip the rest.

    Raises
    ------
    InputError
        When an integer field does not fit a 32-bit PLY ``int``.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    columns = [("x", "<f8", P[:, 0]), ("y", "<f8", P[:, 1]), ("z", "<f8", P[:, 2])]
    flat = {}
    for name, values in fields.items():
        v = np.asarray(values)
        v = v.reshape(len(P), int(np.prod(v.shape[1:])))  # explicit width: an empty frame has 0 points
        flat.update({name: v[:, 0]} if v.shape[1] == 1 else {f"{name}_{'xyz'[i]}": v[:, i] for i in range(v.shape[1])})
    for name, v in flat.items():
        if v.dtype.kind in "iub":
            if len(v) and (v.min() < np.iinfo(np.int32).min or v.max() > np.iinfo(np.int32).max):
                raise InputError(f"PLY field {name} does not fit a PLY int")
            columns.append((name, "<i4", v))
        else:
            columns.append((name, "<f8", v.astype(float)))
    table = np.empty(len(P), dtype=[(n, t) for n, t, _ in columns])
    for name, _, values in columns:
        table[name] = values
    ply_type = {"<f8": "double", "<i4": "int"}
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(P)}\n"
              + "".join(f"property {ply_type[t]} {n}\n" for n, t, _ in columns)
              + "end_header\n")
    return header.encode("ascii") + table.tobytes()
