"""Point clouds from files: PLY/PCD (open3d), plain XYZ CSV, or one frame of points.csv."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError
from pcstrain.io.atomic import atomic_path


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
            from pcstrain.series import read_points_csv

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


def write_scalar_cloud(points: np.ndarray, scalars: dict[str, np.ndarray], path: str | os.PathLike) -> None:
    """A point cloud with named scalar fields as a VTK PolyData file (.vtp) for ParaView, atomically."""
    import pyvista as pv

    cloud = pv.PolyData(np.ascontiguousarray(points, float))
    for name, values in scalars.items():
        cloud.point_data[name] = np.asarray(values, float)
    with atomic_path(path) as tmp:
        cloud.save(str(tmp))
