"""Strain precision predicted from position noise, by propagation through the CST formula.

For small strains each point's strain is linear in the vertex displacements: in a
triangle, e_xx = sum_v dN_v/dx (u_v . x), e_yy = sum_v dN_v/dy (u_v . y),
e_xy = 1/2 sum_v [dN_v/dy (u_v . x) + dN_v/dx (u_v . y)], with N_v the linear shape
functions (the tyre paper's Eq. 10), and a point averages its triangles. With
independent noise of standard deviation sigma on every coordinate of every
displacement, the variance of each strain component is sigma^2 times the sum of
squares of its coefficients.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix

from pcstrain.mesh.cst import TriangleFrames, _inv2
from pcstrain.mesh.meshing import Mesh


def strain_noise(mesh: Mesh, frames: TriangleFrames, sigma_displacement: float,
                 weights: np.ndarray | None = None) -> np.ndarray:
    """Predicted standard deviation (N, 3) of e_xx, e_yy, e_xy at each point.

    ``sigma_displacement`` is the noise of one displacement coordinate; when the
    reference and current positions each carry noise sigma, it is sigma * sqrt(2).
    """
    cov = np.broadcast_to(sigma_displacement ** 2 * np.eye(3), (mesh.n_points, 3, 3))
    return strain_sigma(mesh, frames, cov, weights=weights)


def strain_sigma(mesh: Mesh, frames: TriangleFrames, covariance: np.ndarray, ok: np.ndarray | None = None,
                 weights: np.ndarray | None = None) -> np.ndarray:
    """Standard deviation (N, 3) of e_xx, e_yy, e_xy at each point from each point's displacement covariance.

    Parameters
    ----------
    mesh : Mesh
    frames : TriangleFrames
        The reference triangles' local axes (the linearisation's geometry).
    covariance : (N, 3, 3)
        Covariance of each point's displacement, mm^2 (points independent of each other).
    ok : (M,) bool, optional
        Triangles that enter the points' averages in this frame (default: every
        triangle the reference allows).
    weights : (M,), optional
        Triangle weights of the average (default equal).

    Returns
    -------
    (N, 3) ndarray, NaN where a point has no triangle.
    """
    tri = mesh.triangles
    M = len(tri)
    Einv = _inv2(frames.edges)  # rows: dN2, dN3 with respect to (x, y)
    grad = np.empty((M, 3, 2))
    grad[:, 1] = Einv[:, 0]
    grad[:, 2] = Einv[:, 1]
    grad[:, 0] = -grad[:, 1] - grad[:, 2]
    use = frames.ok & np.all(np.isfinite(grad), axis=(1, 2))
    if ok is not None:
        use &= ok
    w = np.ones(M) if weights is None else np.asarray(weights, float)
    w = np.where(use, w, 0.0)
    members = mesh.owner[:, None] if mesh.owner is not None else tri
    point = members.ravel()
    trin = np.repeat(np.arange(M), members.shape[1])
    wsum = np.bincount(point, w[trin], minlength=mesh.n_points)
    wn = np.where(wsum[point] > 0, w[trin] / np.where(wsum[point] > 0, wsum[point], 1), 0.0)
    # Coefficient vectors (3-D) of each component with respect to each vertex displacement.
    x, y = frames.x, frames.y
    coeff = {
        "xx": grad[:, :, 0:1] * x[:, None, :],
        "yy": grad[:, :, 1:2] * y[:, None, :],
        "xy": 0.5 * (grad[:, :, 1:2] * x[:, None, :] + grad[:, :, 0:1] * y[:, None, :]),
    }
    rows = np.repeat(point, 3)
    cols = tri[trin].ravel()
    cov = np.nan_to_num(np.asarray(covariance, float))
    out = np.full((mesh.n_points, 3), np.nan)
    for k, comp in enumerate(("xx", "yy", "xy")):
        c = np.nan_to_num(coeff[comp][trin])  # (incidences, 3 vertices, 3 xyz)
        shape = (mesh.n_points, mesh.n_points)
        G = [coo_matrix(((wn[:, None] * c[:, :, d]).ravel(), (rows, cols)), shape=shape).tocsr() for d in range(3)]
        # var_k = sum over vertices v of g_v^T cov_v g_v, g_v the 3-vector of point k's coefficients of v.
        total = np.zeros(mesh.n_points)
        for a in range(3):
            for b in range(3):
                total += G[a].multiply(G[b]) @ cov[:, a, b]
        out[:, k] = np.where(wsum > 0, np.sqrt(np.maximum(total, 0.0)), np.nan)
    return out
