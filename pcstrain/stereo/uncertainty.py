"""Covariance of triangulated points from the covariance of their pixels.

The triangulation's Jacobian with respect to every camera's pixel comes from the
triangulation itself (:func:`pcstrain.stereo.reconstruct.triangulate_pixels`, through
each ray's pixel footprint at the point, so refraction and lens distortion are in it
as in the points); cov(X) = sum over camera pairs of J_c cov(pixel_c, pixel_d) J_d^T.
"""
from __future__ import annotations

import numba
import numpy as np


def propagate(jacobian: np.ndarray, pixel_covariance: np.ndarray) -> np.ndarray:
    """cov(X) (n, 3, 3) = sum over camera pairs (c, d) of J_c cov(pixel_c, pixel_d) J_d^T.

    Parameters
    ----------
    jacobian : (K, n, 3, 2)
    pixel_covariance : (K, n, 2, 2) or (K, K, n, 2, 2), px^2
        Per camera (cameras independent), or every camera pair's cross-covariance.

    Returns
    -------
    (n, 3, 3) ndarray, mm^2.
    """
    J = np.ascontiguousarray(jacobian, dtype=float)
    C = np.asarray(pixel_covariance, dtype=float)
    out = np.empty(J.shape[1:3] + (3,))
    # Per camera: the (K, 1, n, 2, 2) view of the diagonal blocks, each camera paired with itself alone.
    _sandwich(J, np.ascontiguousarray(C[:, None] if C.ndim == 4 else C), C.ndim == 4, out)
    return out


@numba.njit(cache=True)
def _sandwich(J, C, diagonal, out):
    """out[n] = sum over camera pairs (k, l) of J[k, n] C[k, l, n] J[l, n]^T (k = l alone when ``diagonal``)."""
    K, n = J.shape[0], J.shape[1]
    for m in range(n):
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(K):
                    for l in range(K):
                        if diagonal and l != k:
                            continue
                        c = C[k, 0 if diagonal else l, m]
                        acc += (J[k, m, i, 0] * (c[0, 0] * J[l, m, j, 0] + c[0, 1] * J[l, m, j, 1])
                                + J[k, m, i, 1] * (c[1, 0] * J[l, m, j, 0] + c[1, 1] * J[l, m, j, 1]))
                out[m, i, j] = acc


def tracked_pixel_covariance(stereo: np.ndarray, warp: np.ndarray, temporal: np.ndarray) -> np.ndarray:
    """Joint covariance (K, K, n, 2, 2) of the pixels of a later frame, each camera matched against its
    own frame-0 image at the frame-0 stereo matches.

    A match's error is its reference image's noise through -H^-1 J^T plus its current
    image's, each half of its covariance (equal noise). The temporal matches' shape
    functions are part of the stereo matches' (first order in second), so where two
    matches share an image the shared error is the smaller match's half share:

    - the reference camera's frame-0 noise (an apparent shift d of its subset) moves its
      own pixel by -d and camera k's by -A_k d (A_k the stereo warp's linear part):
      cross-covariance cov(d) A_k^T, cov(d) half the reference camera's temporal match;
    - camera k's frame-0 noise enters its stereo and its temporal match with opposite
      signs: it cancels the temporal match's half share, which its current image's
      noise adds back, so camera k's pixel keeps the stereo match's covariance;
    - between two other cameras the common part is d again, each stereo match's half share.

    Measured against 20 noise draws of a rendered stereo scene: position scatter within 3 %.

    Parameters
    ----------
    stereo : (K, n, 2, 2)
        Frame-0 pixel covariances (zero for the reference camera).
    warp : (K, n, 2, 2)
        A_k of each camera's stereo match (identity for the reference camera).
    temporal : (K, n, 2, 2)
        Each camera's match of this frame against its frame-0 image.

    Returns
    -------
    (K, K, n, 2, 2) ndarray
    """
    K = len(stereo)
    with np.errstate(invalid="ignore"):
        Ainv = np.linalg.inv(np.where(np.isfinite(warp), warp, np.eye(2)))
    T = lambda a: np.swapaxes(a, -1, -2)  # noqa: E731
    # cov(d) as each camera's stereo match sees it (its half share, in reference-camera pixels).
    share = 0.5 * Ainv @ stereo @ T(Ainv)
    out = np.empty((K, K) + stereo.shape[1:])
    out[0, 0] = temporal[0]
    for c in range(1, K):
        out[c, c] = stereo[c]
        out[0, c] = 0.5 * temporal[0] @ T(warp[c])
        out[c, 0] = T(out[0, c])
        for d in range(1, K):
            if d != c:
                out[c, d] = warp[c] @ (0.5 * (share[c] + share[d])) @ T(warp[d])
    return out
