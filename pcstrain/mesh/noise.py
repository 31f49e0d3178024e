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
    tri = mesh.triangles
    M = len(tri)
    Einv = _inv2(frames.edges)  # rows: dN2, dN3 with respect to (x, y)
    grad = np.empty((M, 3, 2))
    grad[:, 1] = Einv[:, 0]
    grad[:, 2] = Einv[:, 1]
    grad[:, 0] = -grad[:, 1] - grad[:, 2]
    ok = frames.ok & np.all(np.isfinite(grad), axis=(1, 2))
    w = np.ones(M) if weights is None else np.asarray(weights, float)
    w = np.where(ok, w, 0.0)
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
    out = np.full((mesh.n_points, 3), np.nan)
    for k, comp in enumerate(("xx", "yy", "xy")):
        c = np.nan_to_num(coeff[comp][trin])  # (incidences, 3 vertices, 3 xyz)
        total = np.zeros(mesh.n_points)
        for d in range(3):
            data = (wn[:, None] * c[:, :, d]).ravel()
            G = coo_matrix((data, (rows, cols)), shape=(mesh.n_points, mesh.n_points)).tocsr()
            total += np.asarray(G.multiply(G).sum(axis=1)).ravel()
        out[:, k] = np.where(wsum > 0, sigma_displacement * np.sqrt(total), np.nan)
    return out
