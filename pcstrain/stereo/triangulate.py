"""Pixels to 3-D points: least-squares intersection of (refracted) camera rays (the triaxial
paper's Eq. 2, for N cameras), refined to the least reprojection error."""
from __future__ import annotations

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.optics.cell import RAY_OK, camera_fluid_rays


def intersect_rays(origins: np.ndarray, directions: np.ndarray,
                   metric: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Point closest to K rays in the least-squares sense, for M points at once.

    Parameters
    ----------
    origins, directions : (K, M, 3) arrays
        Ray origins and unit directions, K rays per point.
    metric : (K, M, 3, 3) array, optional
        Symmetric weights W: X minimises the sum over the rays of w^T W w, w = X - origin.
        By default W = I - d d^T, the squared perpendicular distance to each ray.

    Returns
    -------
    X : (M, 3) ndarray
        The intersections (NaN where any ray is NaN or the system is singular, e.g. parallel rays).
    gap : (M,) ndarray
        RMS perpendicular distance from X to the K rays, mm.
    """
    o = np.asarray(origins, float)
    d = np.asarray(directions, float)
    W = np.eye(3) - d[..., :, None] * d[..., None, :] if metric is None else np.asarray(metric, float)
    A = W.sum(axis=0)
    b = np.einsum("kmij,kmj->mi", W, o)
    X = np.full((A.shape[0], 3), np.nan)
    ok = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(b), axis=1)
    ok[ok] = np.abs(np.linalg.det(A[ok])) > 1e-12 * np.maximum(np.abs(A[ok]).max(axis=(1, 2)), 1.0) ** 3
    X[ok] = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    off = X[None] - o
    perp = off - np.sum(off * d, axis=-1, keepdims=True) * d
    gap = np.sqrt(np.mean(np.sum(perp ** 2, axis=-1), axis=0))
    return X, gap


def _footprint(X: np.ndarray, main, neighbour) -> np.ndarray:
    """(M, 3): where the neighbouring pixel's ray passes X's depth, relative to the main ray, across it."""
    def at_depth(o, d):
        return o + np.sum((X - o) * d, axis=-1, keepdims=True) * d

    v = at_depth(neighbour.origins, neighbour.directions) - at_depth(main.origins, main.directions)
    return v - np.sum(v * main.directions, axis=-1, keepdims=True) * main.directions


def triangulate_pixels(rig: Rig, pixels: np.ndarray, jacobian: bool = False) -> tuple[np.ndarray, ...]:
    """Intersection of every camera's (refracted) ray, refined to the least reprojection error.

    The rays are first intersected by least squares (the triaxial paper's Eq. 2). Then
    each camera's pixel footprint at the point, B (3 x 2, mm per px across the ray,
    from the rays through the neighbouring pixels, so the cell wall's cylindrical-lens
    magnification is included), turns a point's offset w from the ray into a pixel
    error |B+ w|; the point minimising the sum of those squares is found in closed form
    (the first-order reprojection minimiser). Returns points, RMS ray gap (mm), RMS
    reprojection residual (px) and an ok mask; with ``jacobian`` also dX/d(pixel)
    (K, M, 3, 2): a pixel step d moves its ray across the point by B d, which moves the
    minimiser by A^-1 P d (A = sum P P^T, P = B (B^T B)^-1), refraction included through B.
    """
    rays = [camera_fluid_rays(cam, rig.cell, uv) for cam, uv in zip(rig.cameras.values(), pixels)]
    ok = np.all([r.status == RAY_OK for r in rays], axis=0)
    o = np.stack([r.origins for r in rays])
    d = np.stack([r.directions for r in rays])
    X, _ = intersect_rays(o, d)  # the start: where the first-order footprints are taken
    metrics, projectors = [], []
    for cam, uv, r in zip(rig.cameras.values(), pixels, rays):
        B = np.stack([_footprint(X, r, camera_fluid_rays(cam, rig.cell, uv + step))
                      for step in ((1.0, 0.0), (0.0, 1.0))], axis=2)  # (M, 3, 2)
        with np.errstate(invalid="ignore"):
            G = np.transpose(B, (0, 2, 1)) @ B
            det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
            fine = np.isfinite(det) & (det > 0)
            Ginv = np.full_like(G, np.nan)
            Ginv[fine] = np.linalg.inv(G[fine])
        P = B @ Ginv  # (M, 3, 2): w -> pixel error is P^T w
        metrics.append(P @ np.transpose(P, (0, 2, 1)))
        projectors.append(P)
    M = np.stack(metrics)  # (K, M, 3, 3)
    X, gap = intersect_rays(o, d, M)
    good = ok & np.all(np.isfinite(X), axis=1)
    X[~good], gap[~good] = np.nan, np.nan
    w = X[None] - o
    reproj = np.sqrt(np.maximum(np.mean(np.einsum("kmi,kmij,kmj->km", w, M, w), axis=0), 0.0))
    if not jacobian:
        return X, gap, reproj, good
    J = np.full((len(projectors),) + X.shape + (2,), np.nan)
    J[:, good] = np.linalg.solve(M.sum(axis=0)[good][None], np.stack(projectors)[:, good])
    return X, gap, reproj, good, J


def triangulate(rig: Rig, pixels: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """3-D points from matching pixels in every camera of ``rig``, refracted through its cell if it has one.

    Parameters
    ----------
    rig : Rig
        The cameras (in order) and the optional cell.
    pixels : list of (M, 2) arrays
        One per camera of ``rig``: where each point is seen, px.

    Returns
    -------
    X : (M, 3) ndarray
        Points in mm in the rig's world frame (NaN where a ray misses the cell or the rays are parallel).
    reproj : (M,) ndarray
        RMS reprojection residual, px (to first order).
    """
    X, _, reproj, _ = triangulate_pixels(rig, np.stack([np.asarray(p, float) for p in pixels]))
    return X, reproj
