"""Off-screen 3-D strain maps (pyvista/VTK); the VTK files for ParaView are written by :mod:`pcstrain.io.vtk`.

Rendering goes through EGL, never a window, so it works on machines with no display.
Where no OpenGL back end exists VTK can crash the process outright, so
:func:`rendering_available` probes it once in a subprocess before anything draws.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError
from pcstrain._atomic import atomic_path, make_folder

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")

_PROBE = ("import pyvista as pv; p = pv.Plotter(off_screen=True, window_size=(32, 32)); "
          "p.add_mesh(pv.Sphere()); p.screenshot(None); print('ok')")


@functools.lru_cache(maxsize=1)
def rendering_available() -> bool:
    """True when off-screen OpenGL rendering works here (probed in a child process)."""
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120,
                             env={**os.environ})
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and out.stdout.strip().endswith("ok")


def surface_polydata(points: np.ndarray, triangles: np.ndarray | None, fields: dict[str, np.ndarray]):
    """PyVista PolyData of the points that have a position, with the triangles whose three corners have one.

    Parameters
    ----------
    points : (N, 3) ndarray
        A lost point (NaN) is left out, never put at the origin.
    triangles : (T, 3) int ndarray or None
        None: a point cloud (one vertex cell per point).
    fields : dict of (N,) or (N, k) ndarray
        Point data by name; integer fields stay integers, the rest become float.

    Returns
    -------
    pyvista.PolyData
    """
    import pyvista as pv

    P = np.asarray(points, float)
    keep = np.all(np.isfinite(P), axis=1)
    if triangles is None:
        mesh = pv.PolyData(np.ascontiguousarray(P[keep]))
    else:
        index = np.cumsum(keep) - 1
        tri = np.asarray(triangles, np.int64).reshape(-1, 3)
        tri = index[tri[np.all(keep[tri], axis=1)]]
        mesh = pv.PolyData(np.ascontiguousarray(P[keep]), np.column_stack([np.full(len(tri), 3), tri]).ravel())
    if keep.any():  # a frame that lost every point is an empty cloud, without fields
        for name, values in fields.items():
            values = np.asarray(values)
            mesh.point_data[name] = values[keep] if values.dtype.kind in "iu" else values[keep].astype(float)
    return mesh


#: Camera presets: view direction (from the camera to the surface) and up vector.
VIEWS = {"front": ((0, 1, 0), (0, 0, 1)), "rear": ((0, -1, 0), (0, 0, 1)), "inside": ((0, 0, 1), (0, -1, 0)),
         "cameras": ((0, 0, 1), (0, -1, 0))}


def strain_map(points: np.ndarray, triangles: np.ndarray, values: np.ndarray, path: str | os.PathLike, label: str,
               limits: tuple[float, float] | None = None, view: str | tuple = "cameras",
               size: tuple[int, int] = (900, 700), title: str = "") -> None:
    """PNG of a triangulated surface coloured by ``values`` (NaN shown grey), with a scalar bar.

    Parameters
    ----------
    points : (N, 3) ndarray
    triangles : (T, 3) int ndarray
    values : (N,) ndarray
    path : path-like
    label : str
    limits : (float, float), optional
        Colour range; pass the same for every frame of a series so colours compare.
    view : str or (direction, up)
        A preset of :data:`VIEWS` or a view direction and up vector.
    size : (int, int)
        Pixels.
    title : str

    Raises
    ------
    InputError
        When off-screen OpenGL is not available here.
    """
    import pyvista as pv

    if not rendering_available():
        raise InputError("no off-screen OpenGL here: install libegl1 or libosmesa6 to render strain maps")
    mesh = surface_polydata(points, triangles, {label: values})
    ok = np.isfinite(values)
    if limits is None:
        limits = (float(np.nanpercentile(values, 1)), float(np.nanpercentile(values, 99))) if ok.any() else (0.0, 1.0)
    direction, up = VIEWS[view] if isinstance(view, str) else view
    plotter = pv.Plotter(off_screen=True, window_size=size)
    plotter.set_background("white")
    plotter.add_mesh(mesh, scalars=label, clim=limits, cmap="jet", nan_color="lightgrey",
                     scalar_bar_args={"title": label, "color": "black", "vertical": True, "fmt": "%.4f",
                                      # inside the frame, labels included
                                      "position_x": 0.80, "position_y": 0.1, "width": 0.06, "height": 0.8})
    if title:
        plotter.add_text(title, font_size=10, color="black")
    centre = mesh.center
    dist = 2.5 * mesh.length
    plotter.camera_position = [tuple(np.asarray(centre) - dist * np.asarray(direction, float)), centre, up]
    plotter.reset_camera()
    with atomic_path(path) as tmp:
        plotter.screenshot(str(tmp))
    plotter.close()


def strain_map_series(positions: np.ndarray, triangles: np.ndarray, values: np.ndarray, folder: str | os.PathLike,
                      label: str, view: str | tuple = "cameras", limits: tuple[float, float] | None = None,
                      frames: list[int] | None = None, size: tuple[int, int] = (900, 700)) -> list[Path]:
    """One 3-D map per frame (``positions`` (F, N, 3), ``values`` (F, N)) on one colour scale and one
    camera (fixed on the first frame drawn), so frames compare and animate; returns the PNG paths."""
    folder = make_folder(folder)
    frames = list(range(1, len(values))) if frames is None else frames
    if limits is None:
        sel = np.asarray(values)[frames]
        limits = (float(np.nanpercentile(sel, 1)), float(np.nanpercentile(sel, 99))) if np.isfinite(sel).any() else (0.0, 1.0)
    paths = []
    for f in frames:
        paths.append(folder / f"{label}_{f:05d}.png")
        strain_map(positions[f], triangles, values[f], paths[-1], label, limits, view, size, f"{label}, frame {f}")
    return paths
