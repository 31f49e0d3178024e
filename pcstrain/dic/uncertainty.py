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

A Gaussian prefilter makes the noise of neighbouring pixels correlated (correlation
rho, the filter's autocorrelation), so the increment's covariance becomes the sandwich
sigma_r^2 H^-1 (J^T rho J) H^-1; :func:`noise_correlation` gives its inflation over
sigma_r^2 H^-1 per subset from the reference's own gradients.
"""
from __future__ import annotations

import numpy as np

from pcstrain.dic.icgn import basis, n_params
from pcstrain.dic.preprocess import gaussian_kernel


def translation_inverse(chol: np.ndarray, ok: np.ndarray, order: int) -> np.ndarray:
    """The translation block (n, 2, 2) of each subset's inverse Gauss-Newton Hessian, NaN where its
    Cholesky factor is not (``ok`` False): it depends on the reference alone.

    Parameters
    ----------
    chol : (n, p, p)
        Lower Cholesky factors of the subsets' Gauss-Newton Hessians.
    ok : (n,) bool
        Where the factors hold.
    order : int
        Shape-function order (:mod:`pcstrain.dic.icgn`'s parameter order).

    Returns
    -------
    (n, 2, 2) ndarray
    """
    npar = n_params(order)
    out = np.full((len(ok), 2, 2), np.nan)
    k = np.flatnonzero(ok)
    if len(k):
        # H^-1 = L^-T L^-1: inner products of the columns of L^-1 at u and v.
        e = np.zeros((npar, 2))
        e[0, 0] = e[basis(order).shape[0], 1] = 1.0
        z = np.linalg.solve(chol[k], np.broadcast_to(e, (len(k), npar, 2)))
        out[k] = np.swapaxes(z, 1, 2) @ z
    return out


def match_covariance(texture: np.ndarray, zncc: np.ndarray, hinv: np.ndarray, params: np.ndarray,
                     valid: np.ndarray, half: int, order: int, inflation: np.ndarray | None = None) -> np.ndarray:
    """Covariance (n, 2, 2) of the displacement (u, v) at each subset centre, px^2.

    The converged residual needs no second pass over the images: with the ZNSSD's
    intensity ratio |f - f_mean| / |g - g_mean|, SSD = 2 |f - f_mean|^2 (1 - ZNCC).

    Parameters
    ----------
    texture : (n,)
        Each reference subset's intensity standard deviation (over its (2 half + 1)^2 pixels).
    zncc : (n,)
        The matches' ZNCC at convergence.
    hinv : (n, 2, 2)
        The translation blocks of the subsets' inverse Hessians (:func:`translation_inverse`).
    params : (n, p)
        Converged warps (first or second order, :mod:`pcstrain.dic.icgn`'s parameter order).
    valid : (n,) bool
        Points to evaluate; the others get NaN.
    half, order
        Subset half-width and shape-function order.
    inflation : (n,), optional
        Variance factor per subset for correlated pixel noise (:func:`noise_correlation`).

    Returns
    -------
    (n, 2, 2) ndarray, NaN where the point is not valid.
    """
    n = len(valid)
    npar = n_params(order)
    nb = basis(order).shape[0]
    out = np.full((n, 2, 2), np.nan)
    k = np.flatnonzero(valid)
    if len(k) == 0:
        return out
    m = (2 * half + 1) ** 2
    var = 2.0 * m * texture[k] ** 2 * np.clip(1.0 - zncc[k], 0.0, None) / (m - npar)
    if inflation is not None:
        var = var * inflation[k]
    p = params[k]
    A = np.empty((len(k), 2, 2))
    A[:, 0, 0] = 1.0 + p[:, 1]
    A[:, 0, 1] = p[:, 2]
    A[:, 1, 0] = p[:, nb + 1]
    A[:, 1, 1] = 1.0 + p[:, nb + 2]
    out[k] = var[:, None, None] * (A @ hinv[k] @ np.swapaxes(A, 1, 2))
    return out


def noise_correlation(gx: np.ndarray, gy: np.ndarray, origin: tuple[int, int], centres: np.ndarray, half: int,
                      sigma: float) -> np.ndarray:
    """Variance inflation (n,) of each subset's match from noise correlated by a Gaussian prefilter.

    For white noise filtered by a Gaussian of ``sigma`` px the pixels' noise correlation is
    rho = (k * k) / sum(k^2) per axis (k the filter's kernel), and the translation's variance
    grows by kappa = sum g (rho * g) / sum g^2 over the subset (g the gradients): 1 for no
    filter, up to 4 pi sigma^2 where the gradients vary slowly against rho.

    Parameters
    ----------
    gx, gy : (H, W) ndarray
        Gradients of the prefiltered reference, pixel [0, 0] at image position ``origin`` (x, y).
    centres : (n, 2) int ndarray
        Subset centres, image pixels.
    half : int
        Subset half-width, px.
    sigma : float
        The prefilter's standard deviation, px (0: none).

    Returns
    -------
    (n,) ndarray, >= 1 where defined (1 without a prefilter).
    """
    import cv2

    c = np.asarray(centres, np.int64)
    if sigma <= 0 or len(c) == 0:
        return np.ones(len(c))
    k = gaussian_kernel(sigma)
    rho = np.convolve(k, k) / np.sum(k ** 2)
    num = np.zeros_like(gx, dtype=np.float64)
    den = np.zeros_like(gx, dtype=np.float64)
    for g in (np.asarray(gx, np.float64), np.asarray(gy, np.float64)):
        num += g * cv2.sepFilter2D(g, cv2.CV_64F, rho, rho, borderType=cv2.BORDER_REFLECT)
        den += g * g
    side = 2 * half + 1
    box_num = cv2.boxFilter(num, cv2.CV_64F, (side, side), normalize=False, borderType=cv2.BORDER_CONSTANT)
    box_den = cv2.boxFilter(den, cv2.CV_64F, (side, side), normalize=False, borderType=cv2.BORDER_CONSTANT)
    col, row = c[:, 0] - origin[0], c[:, 1] - origin[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        kappa = box_num[row, col] / box_den[row, col]
    return np.where(np.isfinite(kappa), np.maximum(kappa, 1.0), 1.0)
