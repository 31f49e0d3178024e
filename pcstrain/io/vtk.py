"""VTK files for ParaView: one PolyData file (.vtp) per frame and the .pvd time index over them."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from pcstrain._atomic import atomic_open, atomic_path, make_folder
from pcstrain.errors import InputError
from pcstrain.render.maps import surface_polydata


def write_vtp(mesh, path: str | os.PathLike) -> Path:
    """A pyvista PolyData as a .vtp file, atomically.

    Parameters
    ----------
    mesh : pyvista.PolyData
    path : path-like

    Returns
    -------
    Path
        ``path``.
    """
    with atomic_path(path) as tmp:
        _save(mesh, tmp)
    return Path(path)


def vtp_bytes(mesh) -> bytes:
    """A pyvista PolyData as the bytes of its .vtp file (made where no output folder is at hand).

    Parameters
    ----------
    mesh : pyvista.PolyData

    Returns
    -------
    bytes
        What :func:`write_vtp` writes.
    """
    with tempfile.TemporaryDirectory(prefix="pcstrain-vtp-") as tmp:
        path = Path(tmp) / "frame.vtp"
        _save(mesh, path)
        return path.read_bytes()


def _save(mesh, path: Path) -> None:
    # LZ4 (read by ParaView since VTK 8): a quarter of zlib's time for ~10 % larger files, and a
    # series' VTPs are most of its output-writing time. The arrays go raw after the XML (appended data),
    # not in base64 inside it as pyvista's save puts them: per 11k-point frame cloud 5 ms CPU for
    # 2.6 MB, against 28 ms for 3.4 MB.
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(mesh)
    writer.SetFileName(str(path))
    writer.SetCompressorTypeToLZ4()
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    if not writer.Write():
        raise InputError(f"{path}: cannot write the VTK file")


def write_vtk_series(meshes: Iterable, pvd: str | os.PathLike, frames_dir: str) -> Path:
    """Each frame's PolyData to ``frames_dir/frame_NNNNN.vtp`` beside ``pvd``, then the .pvd index.

    Parameters
    ----------
    meshes : iterable of pyvista.PolyData
        One per frame, in order (a generator keeps memory flat over a long series).
    pvd : path-like
        The time index to write; the frame files go in ``frames_dir`` beside it.
    frames_dir : str
        Folder name, relative to the .pvd's folder (made if missing).

    Returns
    -------
    Path
        ``pvd``.
    """
    pvd = Path(pvd)
    make_folder(pvd.parent / frames_dir)
    files = []
    for k, mesh in enumerate(meshes):
        files.append(f"{frames_dir}/frame_{k:05d}.vtp")
        write_vtp(mesh, pvd.parent / files[-1])
    return write_pvd(pvd, files)


def write_pvd(pvd: str | os.PathLike, files: Sequence[str]) -> Path:
    """The .pvd time index over the frames' .vtp ``files`` (relative to the .pvd's folder), in order.

    Parameters
    ----------
    pvd : path-like
    files : sequence of str
        Frame ``k``'s .vtp file at timestep ``k``.

    Returns
    -------
    Path
        ``pvd``.
    """
    entries = [f'    <DataSet timestep="{k}" file="{name}"/>' for k, name in enumerate(files)]
    with atomic_open(pvd) as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                 + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")
    return Path(pvd)


def write_strain_vtk(points: np.ndarray, triangles: np.ndarray, fields: dict[str, np.ndarray], folder: str | os.PathLike,
                     name: str = "strain", ids: np.ndarray | None = None) -> Path:
    """One .vtp per frame (every field as point data) and a .pvd time index.

    Parameters
    ----------
    points : (F, N, 3) ndarray
        Positions in mm; a point whose position is NaN in a frame is left out of that frame's file.
    triangles : (T, 3) int ndarray
        The mesh, by point index.
    fields : dict of (F, N) ndarray
        Point data by name.
    folder : path-like
        Gets ``NAME.pvd`` and ``NAME_frames/``.
    name : str
    ids : (N,) int ndarray, optional
        Written as the ``id`` point field, so each point can be followed across frames.

    Returns
    -------
    Path
        The .pvd file.
    """
    def frame(f: int):
        data = {k: v[f] for k, v in fields.items()}
        if ids is not None:
            data = {"id": np.asarray(ids, np.int64), **data}
        return surface_polydata(points[f], triangles, data)

    return write_vtk_series((frame(f) for f in range(len(points))), Path(folder) / f"{name}.pvd", f"{name}_frames")


def write_scalar_cloud(points: np.ndarray, scalars: dict[str, np.ndarray], path: str | os.PathLike) -> None:
    """A point cloud with named scalar fields as a .vtp file for ParaView, atomically.

    Parameters
    ----------
    points : (N, 3) ndarray
    scalars : dict of (N,) ndarray
    path : path-like
    """
    write_vtp(surface_polydata(points, None, {k: np.asarray(v, float) for k, v in scalars.items()}), path)
