"""Pinhole camera with lens distortion: the one place the projection convention lives.

A world point X maps to the camera frame as ``x_cam = R @ X + t``; normalised
coordinates ``(x, y) = x_cam[:2] / x_cam[2]`` are distorted by the lens model and
mapped to pixels by K. Pixel (row i, column j) has its centre at x = j, y = i (OpenCV).

Lens models, with their coefficients in OpenCV's order:

- ``standard``: Brown (k1, k2, p1, p2, k3);
- ``rational``: (k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4), radial
  (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6), tangential p1, p2 and
  thin prism s1..s4 (``cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL``);
- ``fisheye``: (k1, k2, k3, k4) on the ray angle theta = atan(r),
  theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8) (``cv2.fisheye``).

The standard model is the rational one with k4..s4 zero, so both share one kernel.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pcstrain.choices import Lens
from pcstrain.errors import InputError

#: Lens model name -> number of coefficients in calibration.json's ``dist``.
LENS_MODELS = {Lens.standard.value: 5, Lens.rational.value: 12, Lens.fisheye.value: 4}
_FISHEYE = 2  # kernel code (pcstrain.camera.undistort.FISHEYE); standard and rational share code 0


def lens_coefficients(model: str, dist) -> np.ndarray:
    """Validate a lens model name and its coefficients; missing trailing terms are zero.

    Parameters
    ----------
    model : str
        One of :data:`LENS_MODELS`.
    dist : array_like
        Coefficients in OpenCV's order for that model.

    Returns
    -------
    ndarray
        The coefficients padded to the model's full length.

    Raises
    ------
    InputError
        For an unknown model, too many or non-finite coefficients.
    """
    if model not in LENS_MODELS:
        raise InputError(f"lens model {model!r} is not one of {', '.join(LENS_MODELS)}")
    dist = np.asarray(dist, dtype=float).ravel()
    n = LENS_MODELS[model]
    if dist.size > n:
        raise InputError(f"distortion has {dist.size} coefficients; the {model} lens model has {n}")
    if not np.all(np.isfinite(dist)):
        raise InputError(f"distortion coefficients of the {model} lens model contain NaN or Inf")
    return np.pad(dist, (0, n - dist.size))


def _kernel_args(model: str, dist: np.ndarray) -> tuple[int, np.ndarray]:
    if model == "fisheye":
        return _FISHEYE, np.ascontiguousarray(dist, dtype=float)
    return 0, np.ascontiguousarray(np.pad(np.asarray(dist, float), (0, 12 - len(dist))))


@dataclass
class Camera:
    """Intrinsics K, lens model and distortion, extrinsics R, t, image size.

    Parameters
    ----------
    K : (3, 3) array_like
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : array_like
        Distortion coefficients of ``model`` in OpenCV order (trailing zeros may be left out).
    R : (3, 3) array_like
        World-to-camera rotation.
    t : (3,) array_like
        World-to-camera translation, mm.
    image_size : (int, int)
        (width, height) in pixels.
    model : str
        Lens model: ``standard``, ``rational`` or ``fisheye`` (see the module docstring).
    """

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    image_size: tuple[int, int] = (0, 0)
    model: str = "standard"

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = lens_coefficients(self.model, self.dist)
        self.R = np.asarray(self.R, dtype=float).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=float).reshape(3)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def center(self) -> np.ndarray:
        """Optical centre in world coordinates, ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """3x4 projection matrix ``K [R | t]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points (N, 3) to camera-frame points (N, 3)."""
        return np.asarray(X, dtype=float) @ self.R.T + self.t

    def distort(self, xn: np.ndarray) -> np.ndarray:
        """Apply lens distortion to normalised coordinates (N, 2); NaN beyond a fold of the model."""
        return distort_normalized(xn, self.dist, self.model)

    def undistort(self, xd: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort` by Newton iteration (N, 2) -> (N, 2)."""
        return undistort_normalized(xd, self.dist, self.model)

    def normalized_to_pixels(self, xn: np.ndarray) -> np.ndarray:
        """Distort normalised coordinates and map them to pixels."""
        xd = self.distort(xn)
        K = self.K
        return np.column_stack([K[0, 0] * xd[:, 0] + K[0, 1] * xd[:, 1] + K[0, 2],
                                K[1, 1] * xd[:, 1] + K[1, 2]])

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) to undistorted normalised coordinates (N, 2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        K = self.K
        yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
        xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        return self.undistort(np.column_stack([xd, yd]))

    def project(self, X: np.ndarray) -> np.ndarray:
        """Project world points (N, 3) to pixels (N, 2); points behind the camera give NaN."""
        Xc = self.to_camera(np.asarray(X, dtype=float).reshape(-1, 3))
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = Xc[:, :2] / Xc[:, 2:3]
        xn[Xc[:, 2] <= 0] = np.nan
        return self.normalized_to_pixels(xn)

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels to world rays.

        Returns
        -------
        origin : (3,) ndarray
            The optical centre (shared by every ray).
        directions : (N, 3) ndarray
            Unit direction of each pixel's ray in world coordinates.
        """
        xn = self.pixels_to_normalized(uv)
        d = np.column_stack([xn, np.ones(len(xn))]) @ self.R  # R.T @ d_cam, row-wise
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.center, d


def distort_normalized(xn: np.ndarray, dist: np.ndarray, model: str = "standard") -> np.ndarray:
    """The lens model on normalised coordinates (N, 2).

    Points beyond a fold of the model (where it stops being one-to-one, so the
    point would not be imaged there) come back NaN.
    """
    from pcstrain.camera.undistort import distort_kernel  # numba loads only when points are projected

    xn = np.ascontiguousarray(np.asarray(xn, dtype=float).reshape(-1, 2))
    code, coeffs = _kernel_args(model, lens_coefficients(model, dist))
    return distort_kernel(xn, code, coeffs)


def undistort_normalized(xd: np.ndarray, dist: np.ndarray, model: str = "standard") -> np.ndarray:
    """Invert :func:`distort_normalized` by Newton's method with the analytic Jacobian.

    Converges to machine precision in a few iterations for any distortion a real
    lens has; points where the model folds over (no inverse) come back NaN.
    """
    xd = np.ascontiguousarray(np.asarray(xd, dtype=float).reshape(-1, 2))
    dist = lens_coefficients(model, dist)
    if not np.any(dist) and model != "fisheye":
        return xd.copy()
    from pcstrain.camera.undistort import undistort_kernel  # numba loads only when a lens distorts

    code, coeffs = _kernel_args(model, dist)
    return undistort_kernel(xd, code, coeffs)
