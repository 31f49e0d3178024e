"""Rays through a triaxial cell: two coaxial cylinders (outer and inner wall) and Snell's law.

Backward: a camera ray is intersected with the outer wall, refracted (air to wall),
intersected with the inner wall, refracted again (wall to fluid); what leaves is a
straight ray in the fluid. Forward: for a point in the fluid, the pixel whose traced
ray passes through it, found by Gauss-Newton on the pixel coordinates (the refracted
path obeys Fermat's principle, and is unique for points inside the inner wall).
Rays that miss the cell, graze through the wall only, or meet total internal
reflection are flagged, never bent into a guess.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell

#: Per-ray status.
RAY_OK, RAY_MISSES_CELL, RAY_MISSES_INNER, RAY_TOTAL_REFLECTION = 0, 1, 2, 3
RAY_TEXT = {RAY_OK: "ok", RAY_MISSES_CELL: "misses the cell", RAY_MISSES_INNER: "passes through the wall only",
            RAY_TOTAL_REFLECTION: "total internal reflection"}


@dataclass
class FluidRays:
    """Rays inside the cell: start points on the inner wall, unit directions, and status."""

    origins: np.ndarray
    directions: np.ndarray
    status: np.ndarray


def cylinder_hit(o: np.ndarray, d: np.ndarray, p0, axis, r: float, far: bool = False) -> np.ndarray:
    """Ray parameter of the near (or far) intersection with a cylinder (axis through ``p0``);
    NaN where the ray misses it. The parameter may be negative (behind the origin)."""
    o = np.broadcast_to(np.asarray(o, float), np.shape(d))
    axis = np.asarray(axis, float)
    rel = o - np.asarray(p0, float)
    rp = rel - np.outer(rel @ axis, axis)
    dp = d - np.outer(d @ axis, axis)
    A = np.sum(dp * dp, axis=1)
    B = 2 * np.sum(rp * dp, axis=1)
    C = np.sum(rp * rp, axis=1) - r * r
    disc = B * B - 4 * A * C
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        s = (-B + root) / (2 * A) if far else (-B - root) / (2 * A)
    return np.where((disc > 0) & (A > 0), s, np.nan)


def _outward_normal(p: np.ndarray, p0: np.ndarray, axis: np.ndarray) -> np.ndarray:
    rel = p - p0
    n = rel - np.outer(rel @ axis, axis)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def refract(d: np.ndarray, n: np.ndarray, n1: float, n2: float) -> tuple[np.ndarray, np.ndarray]:
    """Vector Snell's law for unit rays d crossing a surface with unit normal n facing the incoming side.

    Returns the refracted unit directions and a mask of total internal reflection.
    """
    eta = n1 / n2
    cosi = -np.sum(d * n, axis=1)
    k = 1 - eta * eta * (1 - cosi * cosi)
    tir = k < 0
    t = eta * d + (eta * cosi - np.sqrt(np.clip(k, 0, None)))[:, None] * n
    return t / np.linalg.norm(t, axis=1, keepdims=True), tir


def trace_into_cell(cell: Cell, origin: np.ndarray, directions: np.ndarray) -> FluidRays:
    """Trace camera rays through the wall into the fluid (Snell's law at both surfaces).

    Parameters
    ----------
    cell : Cell
    origin : (3,) or (N, 3) ndarray
        One shared origin or one per ray.
    directions : (N, 3) ndarray
        Unit directions.

    Returns
    -------
    FluidRays
    """
    d = np.asarray(directions, float)
    o = np.broadcast_to(np.asarray(origin, float), d.shape)
    p0 = np.asarray(cell.axis_point, float)
    axis = np.asarray(cell.axis_dir, float) / np.linalg.norm(cell.axis_dir)
    status = np.full(len(d), RAY_OK)
    s1 = cylinder_hit(o, d, p0, axis, cell.r_outer, far=False)
    status[~(s1 > 0)] = RAY_MISSES_CELL
    p1 = o + d * s1[:, None]
    n1 = _outward_normal(p1, p0, axis)
    d1, tir1 = refract(d, n1, cell.n_outside, cell.n_wall)
    s2 = cylinder_hit(p1, d1, p0, axis, cell.r_inner, far=False)
    status[(status == RAY_OK) & ~(s2 > 0)] = RAY_MISSES_INNER
    p2 = p1 + d1 * s2[:, None]
    n2 = _outward_normal(p2, p0, axis)
    d2, tir2 = refract(d1, n2, cell.n_wall, cell.n_inside)
    status[(status == RAY_OK) & (tir1 | tir2)] = RAY_TOTAL_REFLECTION
    bad = status != RAY_OK
    p2[bad] = np.nan
    d2[bad] = np.nan
    return FluidRays(p2, d2, status)


def camera_fluid_rays(camera: Camera, cell: Cell | None, uv: np.ndarray) -> FluidRays:
    """Rays from pixels, refracted into the fluid (straight camera rays when there is no cell).

    Parameters
    ----------
    camera : Camera
    cell : Cell or None
    uv : (N, 2) ndarray
        Pixels.

    Returns
    -------
    FluidRays
        Origins on the wall's inner surface, unit directions and a status per ray.
    """
    o, d = camera.rays(uv)
    if cell is None:
        return FluidRays(np.broadcast_to(o, d.shape).copy(), d, np.where(np.all(np.isfinite(d), 1), RAY_OK, RAY_MISSES_CELL))
    return trace_into_cell(cell, o, d)


def project_through_cell(camera: Camera, cell: Cell | None, X: np.ndarray, iterations: int = 20,
                         tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of points inside the cell seen through its wall (the inverse of the ray trace).

    Parameters
    ----------
    camera : Camera
    cell : Cell or None
    X : (N, 3) ndarray
        mm.
    iterations : int
    tol : float
        Convergence, mm of ray miss.

    Returns
    -------
    uv : (N, 2) ndarray
    converged : (N,) bool ndarray
    """
    X = np.asarray(X, float).reshape(-1, 3)
    uv = camera.project(X)
    if cell is None:
        return uv, np.all(np.isfinite(uv), axis=1)
    h = 1e-3

    def miss(uv_):
        r = camera_fluid_rays(camera, cell, uv_)
        w = X - r.origins
        # Perpendicular offset of X from the traced ray.
        return w - np.sum(w * r.directions, axis=1, keepdims=True) * r.directions

    ok = np.zeros(len(X), bool)
    for _ in range(iterations):
        e = miss(uv)
        ex = (miss(uv + [h, 0]) - e) / h
        ey = (miss(uv + [0, h]) - e) / h
        J = np.stack([ex, ey], axis=2)  # (N, 3, 2)
        JtJ = np.transpose(J, (0, 2, 1)) @ J
        Jte = np.einsum("nki,nk->ni", J, e)
        with np.errstate(invalid="ignore"):
            det = JtJ[:, 0, 0] * JtJ[:, 1, 1] - JtJ[:, 0, 1] ** 2
            step = np.column_stack([JtJ[:, 1, 1] * Jte[:, 0] - JtJ[:, 0, 1] * Jte[:, 1],
                                    JtJ[:, 0, 0] * Jte[:, 1] - JtJ[:, 1, 0] * Jte[:, 0]]) / det[:, None]
        uv = uv - step
        ok = np.all(np.abs(step) < tol * 1e3, axis=1) & np.all(np.isfinite(uv), axis=1)
        if ok.all():
            break
    final = np.linalg.norm(miss(uv), axis=1)
    ok &= final < 1e-7
    uv[~ok] = np.nan
    return uv, ok
