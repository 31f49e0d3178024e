"""Least-squares intersection of camera rays (the triaxial paper's Eq. 2, for N cameras)."""
from __future__ import annotations

import numpy as np

from pcstrain.camera.model import Camera


def intersect_rays(origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point closest to K rays in the least-squares sense, for M points at once.

    Parameters
    ----------
    origins, directions : (K, M, 3) arrays
        Ray origins and unit directions, K rays per point.

    Returns
    -------
    X : (M, 3) ndarray
        The intersections (NaN where any ray is NaN or the rays are parallel).
    residual : (M,) ndarray
        RMS distance from X to the K rays, mm.
    """
    o = np.asarray(origins, float)
    d = np.asarray(directions, float)
    eye = np.eye(3)
    proj = eye - d[..., :, None] * d[..., None, :]  # (K, M, 3, 3)
    A = proj.sum(axis=0)
    b = np.einsum("kmij,kmj->mi", proj, o)
    X = np.full((A.shape[0], 3), np.nan)
    ok = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(b), axis=1)
    ok[ok] = np.abs(np.linalg.det(A[ok])) > 1e-12
    X[ok] = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    off = X[None] - o
    perp = off - np.sum(off * d, axis=-1, keepdims=True) * d
    residual = np.sqrt(np.mean(np.sum(perp ** 2, axis=-1), axis=0))
    return X, residual


def triangulate(cameras: list[Camera], pixels: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """3-D points from matching pixels (M, 2) in each camera, with the RMS reprojection error (px)."""
    origins, dirs = [], []
    for cam, uv in zip(cameras, pixels):
        o, d = cam.rays(uv)
        origins.append(np.broadcast_to(o, d.shape))
        dirs.append(d)
    X, _ = intersect_rays(np.stack(origins), np.stack(dirs))
    reproj = np.stack([np.linalg.norm(cam.project(X) - uv, axis=1) for cam, uv in zip(cameras, pixels)])
    return X, np.sqrt(np.mean(reproj ** 2, axis=0))
