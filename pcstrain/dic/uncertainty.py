"""Per-point uncertainty of a 2-D match from its own residual and Gauss-Newton Hessian.

At convergence IC-GN minimises sum r^2 over the subset, with the residual in the
ZNSSD-normalised form r = (f - f_mean) - (|f - f_mean| / |g - g_mean|) (g - g_mean),
g the current image sampled (with the same B-spline) at the warped pixels, and the
increment solved with the reference-side Hessian H = J^T J (J = grad f dW/dp). For
independent noise on the pixels the increment's covariance is then
sigma_r^2 H^-1 with sigma_r^2 = SSD / (n - p), n pixels, p warp parameters: noise of
both images enters sigma_r^2, which is why one estimate serves both. The increment is
composed inversely into the warp, so its translation maps through the warp's linear
part A at the centre: cov(u, v) = A cov(du, dv) A^T.
"""
from __future__ import annotations

import numpy as np

from pcstrain.dic.icgn import basis, n_params
from pcstrain.dic.interpolation import BSplineImage

#: Points per block: bounds the (block, subset pixels) work arrays.
_BLOCK = 512


def _subset_offsets(half: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.arange(-half, half + 1)
    dy, dx = np.meshgrid(d, d, indexing="ij")
    return dx.ravel(), dy.ravel()


def match_covariance(ref_image: np.ndarray, ref_origin: tuple[int, int], centres: np.ndarray, chol: np.ndarray,
                     coef: np.ndarray, cur_origin: np.ndarray, interpolation: int, params: np.ndarray,
                     valid: np.ndarray, half: int, order: int) -> np.ndarray:
    """Covariance (n, 2, 2) of the displacement (u, v) at each subset centre, px^2.

    Parameters
    ----------
    ref_image : (h, w) float
        The prepared reference crop, pixel [0, 0] at image position ``ref_origin`` (x, y).
    centres : (n, 2) int
        Subset centres, image px.
    chol : (n, p, p)
        Lower Cholesky factors of the subsets' Gauss-Newton Hessians.
    coef, cur_origin, interpolation
        The current image's B-spline coefficients over a crop, its image position, and order.
    params : (n, p)
        Converged warps (first or second order, :mod:`pcstrain.dic.icgn`'s parameter order).
    valid : (n,) bool
        Points to evaluate; the others get NaN.
    half, order
        Subset half-width and shape-function order.

    Returns
    -------
    (n, 2, 2) ndarray
        NaN where the point is not valid or its warped subset cannot be sampled.
    """
    n = len(centres)
    npar = n_params(order)
    out = np.full((n, 2, 2), np.nan)
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        return out
    dx, dy = _subset_offsets(half)
    terms = basis(order)
    B = terms[:, 0:1] * dx[None] ** terms[:, 1:2] * dy[None] ** terms[:, 2:3]  # (nb, m)
    nb = B.shape[0]
    m = dx.size
    spline = BSplineImage(coef, interpolation)
    eye = np.eye(npar)
    for s in range(0, len(idx), _BLOCK):
        k = idx[s:s + _BLOCK]
        c = centres[k]
        f = ref_image[(c[:, 1:2] - ref_origin[1]) + dy[None], (c[:, 0:1] - ref_origin[0]) + dx[None]]
        p = params[k]
        x = (c[:, 0:1] - cur_origin[0]) + dx[None] + p[:, :nb] @ B
        y = (c[:, 1:2] - cur_origin[1]) + dy[None] + p[:, nb:] @ B
        g = spline.sample(x, y).reshape(len(k), m)
        f0 = f - f.mean(axis=1, keepdims=True)
        g0 = g - g.mean(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.linalg.norm(f0, axis=1) / np.linalg.norm(g0, axis=1)
        r = f0 - ratio[:, None] * g0
        var = np.sum(r * r, axis=1) / (m - npar)
        # H^-1 = L^-T L^-1: only its translation block is needed.
        Linv = np.linalg.solve(chol[k], np.broadcast_to(eye, (len(k), npar, npar)))
        t = (0, nb)
        Hinv = np.einsum("kai,kaj->kij", Linv[:, :, t], Linv[:, :, t])  # (k, 2, 2)
        A = np.empty((len(k), 2, 2))
        A[:, 0, 0] = 1.0 + p[:, 1]
        A[:, 0, 1] = p[:, 2]
        A[:, 1, 0] = p[:, nb + 1]
        A[:, 1, 1] = 1.0 + p[:, nb + 2]
        out[k] = var[:, None, None] * (A @ Hinv @ np.transpose(A, (0, 2, 1)))
    return out
