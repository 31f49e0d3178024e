"""Pixels to 3-D points: least-squares intersection of (refracted) camera rays (the triaxial
paper's Eq. 2, for N cameras), refined to the least reprojection error."""
from __future__ import annotations

import numba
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
    o = np.ascontiguousarray(origins, float)
    d = np.ascontiguousarray(directions, float)
    W = None if metric is None else np.ascontiguousarray(metric, float)
    X, gap = np.empty((o.shape[1], 3)), np.empty(o.shape[1])
    _intersect_all(o, d, W, X, gap)
    return X, gap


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
    pixels = np.asarray(pixels, float)
    cams = list(rig.cameras.values())
    # Each camera's rays through its pixels and through the neighbouring pixels (+x, +y): (3, K, M, 3).
    rays = [[camera_fluid_rays(cam, rig.cell, uv + step) for cam, uv in zip(cams, pixels)]
            for step in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))]
    ok = np.all([r.status == RAY_OK for r in rays[0]], axis=0)
    o = np.ascontiguousarray([[r.origins for r in per] for per in rays], dtype=float)
    d = np.ascontiguousarray([[r.directions for r in per] for per in rays], dtype=float)
    M = pixels.shape[1]
    X, gap, reproj = np.empty((M, 3)), np.empty(M), np.empty(M)
    J = np.empty((len(cams), M, 3, 2))
    _least_reprojection(o, d, ok, X, gap, reproj, J)
    good = np.isfinite(gap)
    return (X, gap, reproj, good, J) if jacobian else (X, gap, reproj, good)


@numba.njit(cache=True)
def _solve3(A, b, out) -> bool:
    """out = A^-1 b (b: 3 x c) by the adjugate; False where A is non-finite or singular
    (|det A| <= 1e-12 max(max |A|, 1)^3, e.g. parallel rays)."""
    scale = 1.0
    for i in range(3):
        for j in range(3):
            if not np.isfinite(A[i, j]):
                return False
            scale = max(scale, abs(A[i, j]))
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if not abs(det) > 1e-12 * scale ** 3:
        return False
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    for j in range(b.shape[1]):
        b0, b1, b2 = b[0, j], b[1, j], b[2, j]
        out[0, j] = (c00 * b0 + c10 * b1 + c20 * b2) / det
        out[1, j] = (c01 * b0 + c11 * b1 + c21 * b2) / det
        out[2, j] = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return True


@numba.njit(cache=True)
def _perpendicular(d, W):
    """W[k] = I - d[k] d[k]^T: the squared perpendicular distance to each ray as a metric."""
    for k in range(d.shape[0]):
        for i in range(3):
            for j in range(3):
                W[k, i, j] = (1.0 if i == j else 0.0) - d[k, i] * d[k, j]


@numba.njit(cache=True)
def _intersect(o, W, A, b, x) -> bool:
    """x minimising the sum over the rays k of w^T W[k] w, w = x - o[k], leaving A = sum W[k] and
    b = sum W[k] o[k]; False where they are non-finite or A is singular."""
    A[:], b[:] = 0.0, 0.0
    for k in range(o.shape[0]):
        for i in range(3):
            for j in range(3):
                A[i, j] += W[k, i, j]
                b[i, 0] += W[k, i, j] * o[k, j]
    for i in range(3):
        if not np.isfinite(b[i, 0]):
            return False
    return _solve3(A, b, x)


@numba.njit(cache=True)
def _gap(x, o, d) -> float:
    """RMS perpendicular distance from the point x (3 x 1) to the rays (o[k], d[k])."""
    g2 = 0.0
    for k in range(o.shape[0]):
        along = 0.0
        for i in range(3):
            along += (x[i, 0] - o[k, i]) * d[k, i]
        for i in range(3):
            g2 += (x[i, 0] - o[k, i] - along * d[k, i]) ** 2
    return np.sqrt(g2 / o.shape[0])


@numba.njit(cache=True)
def _intersect_all(o, d, W, X, gap):
    """:func:`intersect_rays` for (K, M, 3) rays; ``W`` (K, M, 3, 3) or None for :func:`_perpendicular`."""
    K, M = o.shape[0], o.shape[1]
    A = np.empty((3, 3))
    b = np.empty((3, 1))
    x = np.empty((3, 1))
    Wm = np.empty((K, 3, 3))
    for m in range(M):
        if W is None:
            _perpendicular(d[:, m], Wm)
        else:
            Wm[:] = W[:, m]
        if _intersect(o[:, m], Wm, A, b, x):
            X[m] = x[:, 0]
            gap[m] = _gap(x, o[:, m], d[:, m])
        else:
            X[m], gap[m] = np.nan, np.nan


@numba.njit(cache=True)
def _least_reprojection(o, d, ok, X, gap, reproj, J):
    """Per point: the rays' least-squares intersection, the footprints there, the least-reprojection
    point X, its RMS ray gap and reprojection residual and dX/d(pixel) J (NaN where a ray failed,
    ``ok`` False, or a system is singular). ``o``, ``d``: (3, K, M, 3) rays through each pixel and
    its +x and +y neighbours."""
    K, M = o.shape[1], o.shape[2]
    A = np.empty((3, 3))
    b = np.empty((3, 1))
    x = np.empty((3, 1))
    P = np.empty((K, 3, 2))
    W = np.empty((K, 3, 3))
    B = np.empty((3, 2))
    v = np.empty(3)
    for m in range(M):
        J[:, m] = np.nan
        X[m], gap[m], reproj[m] = np.nan, np.nan, np.nan
        if not ok[m]:
            continue
        # The start: least squares with the squared perpendicular distances.
        _perpendicular(d[0, :, m], W)
        if not _intersect(o[0, :, m], W, A, b, x):
            continue
        # Each camera's footprint B at the start, its projector P = B (B^T B)^-1 and metric P P^T.
        for k in range(K):
            for j in range(2):
                t = 0.0
                tn = 0.0
                for i in range(3):
                    t += (x[i, 0] - o[0, k, m, i]) * d[0, k, m, i]
                    tn += (x[i, 0] - o[1 + j, k, m, i]) * d[1 + j, k, m, i]
                along = 0.0
                for i in range(3):
                    v[i] = (o[1 + j, k, m, i] + tn * d[1 + j, k, m, i]) - (o[0, k, m, i] + t * d[0, k, m, i])
                    along += v[i] * d[0, k, m, i]
                for i in range(3):
                    B[i, j] = v[i] - along * d[0, k, m, i]
            g00 = B[0, 0] * B[0, 0] + B[1, 0] * B[1, 0] + B[2, 0] * B[2, 0]
            g01 = B[0, 0] * B[0, 1] + B[1, 0] * B[1, 1] + B[2, 0] * B[2, 1]
            g11 = B[0, 1] * B[0, 1] + B[1, 1] * B[1, 1] + B[2, 1] * B[2, 1]
            det = g00 * g11 - g01 * g01
            if not (np.isfinite(det) and det > 0):
                det = np.nan
            for i in range(3):
                P[k, i, 0] = (B[i, 0] * g11 - B[i, 1] * g01) / det
                P[k, i, 1] = (B[i, 1] * g00 - B[i, 0] * g01) / det
            for i in range(3):
                for j in range(3):
                    W[k, i, j] = P[k, i, 0] * P[k, j, 0] + P[k, i, 1] * P[k, j, 1]
        if not _intersect(o[0, :, m], W, A, b, x):
            continue
        r2 = 0.0
        for k in range(K):
            for i in range(3):
                v[i] = x[i, 0] - o[0, k, m, i]
            # |P^T w|^2: w^T P P^T w without the cancellation of w's large part along the ray.
            for j in range(2):
                r2 += (P[k, 0, j] * v[0] + P[k, 1, j] * v[1] + P[k, 2, j] * v[2]) ** 2
        X[m] = x[:, 0]
        gap[m] = _gap(x, o[0, :, m], d[0, :, m])
        reproj[m] = np.sqrt(r2 / K)
        for k in range(K):
            _solve3(A, P[k], J[k, m])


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
