"""Camera calibration from known 3-D targets: normalised DLT, RQ decomposition, LM refinement.

This is how the triaxial paper calibrates each camera from its target sheet: the
3x4 projection matrix P from >= 6 non-coplanar targets, split into K (positive
diagonal), a proper rotation R and t, then all parameters (with distortion)
refined on reprojection error.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.linalg import rq
from scipy.optimize import least_squares

from pcstrain.camera.model import Camera
from pcstrain.errors import InputError

#: Smallest ratio of the targets' thinnest to widest spread that counts as non-coplanar.
COPLANAR_RATIO = 1e-3


def _normaliser(pts: np.ndarray) -> np.ndarray:
    """Similarity moving the centroid to 0 and the mean distance to sqrt(dim) (Hartley)."""
    dim = pts.shape[1]
    c = pts.mean(axis=0)
    s = np.sqrt(dim) / np.mean(np.linalg.norm(pts - c, axis=1))
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * c
    return T


def check_targets(X: np.ndarray, uv: np.ndarray) -> None:
    """Raise :class:`InputError` unless there are >= 6 finite, non-coplanar targets."""
    if X.ndim != 2 or X.shape[1] != 3 or uv.shape != (len(X), 2):
        raise InputError(f"DLT: need (N, 3) targets and (N, 2) pixels, got {X.shape} and {uv.shape}")
    if len(X) < 6:
        raise InputError(f"DLT: {len(X)} targets, need at least 6")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(uv))):
        raise InputError("DLT: targets or pixels contain NaN or Inf")
    sv = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    if sv[2] < COPLANAR_RATIO * sv[0]:
        raise InputError(f"DLT: the {len(X)} targets are coplanar (or collinear); a projection matrix needs depth")


def dlt_projection(X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Normalised direct linear transform: the 3x4 P with ``uv ~ P @ [X, 1]``, scaled so ||P[2, :3]|| = 1."""
    X = np.asarray(X, float)
    uv = np.asarray(uv, float)
    check_targets(X, uv)
    T3, T2 = _normaliser(X), _normaliser(uv)
    Xn = (np.column_stack([X, np.ones(len(X))]) @ T3.T)
    xn = (np.column_stack([uv, np.ones(len(uv))]) @ T2.T)
    n = len(X)
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -xn[:, 0:1] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -xn[:, 1:2] * Xn
    _, s, vt = np.linalg.svd(A)
    P = np.linalg.inv(T2) @ vt[-1].reshape(3, 4) @ T3
    P /= np.linalg.norm(P[2, :3])
    # Points must be in front of the camera.
    if np.mean(np.column_stack([X, np.ones(n)]) @ P[2]) < 0:
        P = -P
    return P


def decompose_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split P = K [R | t] by RQ decomposition with K's diagonal positive and det R = +1."""
    M = P[:, :3]
    K, R = rq(M)
    S = np.diag(np.sign(np.diag(K)))
    K, R = K @ S, S @ R
    scale = K[2, 2]
    t = np.linalg.solve(K, P[:, 3])
    if np.linalg.det(R) < 0:  # P was determined up to sign
        R, t = -R, -t
    return K / scale, R, t


@dataclass
class TargetFit:
    """Result of calibrating one camera on known targets."""

    camera: Camera
    rms_px: float
    residuals_px: np.ndarray


#: Distortion terms estimated by default: k1, k2, p1, p2 (k3 is rarely determined by one view).
DEFAULT_DIST_TERMS = (True, True, True, True, False)


def refine_camera(X: np.ndarray, uv: np.ndarray, camera: Camera, dist_terms=DEFAULT_DIST_TERMS,
                  skew: bool = False) -> TargetFit:
    """Levenberg-Marquardt refinement of intrinsics, distortion and pose on reprojection error."""
    X = np.asarray(X, float)
    uv = np.asarray(uv, float)
    mask = np.asarray(dist_terms, bool)
    K = camera.K
    rvec = cv2.Rodrigues(camera.R)[0].ravel()

    def unpack(p):
        fx, fy, cx, cy, s = p[0], p[1], p[2], p[3], p[4] if skew else 0.0
        off = 5 if skew else 4
        dist = np.zeros(5)
        nd = int(mask.sum())
        dist[mask] = p[off:off + nd]
        R = cv2.Rodrigues(p[off + nd:off + nd + 3])[0]
        t = p[off + nd + 3:off + nd + 6]
        return Camera(K=[[fx, s, cx], [0, fy, cy], [0, 0, 1]], dist=dist, R=R, t=t, image_size=camera.image_size)

    p0 = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]] + ([K[0, 1]] if skew else [])
    p0 = np.concatenate([p0, camera.dist[mask], rvec, camera.t])

    def residual(p):
        r = (unpack(p).project(X) - uv).ravel()
        return np.nan_to_num(r, nan=1e6)

    sol = least_squares(residual, p0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    cam = unpack(sol.x)
    res = cam.project(X) - uv
    rms = float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))
    return TargetFit(cam, rms, np.linalg.norm(res, axis=1))


def calibrate_from_targets(X: np.ndarray, uv: np.ndarray, image_size: tuple[int, int],
                           dist_terms=DEFAULT_DIST_TERMS) -> TargetFit:
    """One camera from >= 6 non-coplanar targets: DLT, RQ decomposition, then LM refinement.

    Parameters
    ----------
    X : (N, 3) ndarray
        Target positions, mm.
    uv : (N, 2) ndarray
        Their pixels.
    image_size : (int, int)
        Width, height.
    dist_terms : tuple of bool
        Which of k1, k2, p1, p2, k3 to fit.

    Returns
    -------
    TargetFit

    Raises
    ------
    InputError
        On too few or coplanar targets.
    """
    P = dlt_projection(X, uv)
    K, R, t = decompose_projection(P)
    # The linear model has skew and no distortion; start the non-linear fit square-pixelled.
    K0 = np.array([[K[0, 0], 0.0, K[0, 2]], [0.0, K[1, 1], K[1, 2]], [0, 0, 1]])
    start = Camera(K=K0, R=R, t=t, image_size=image_size)
    return refine_camera(X, uv, start, dist_terms=dist_terms)
