"""Pinhole camera with Brown distortion: the one place the projection convention lives.

A world point X maps to the camera frame as ``x_cam = R @ X + t``; normalised
coordinates ``(x, y) = x_cam[:2] / x_cam[2]`` are distorted with OpenCV's
(k1, k2, p1, p2, k3) model and mapped to pixels by K. Pixel (row i, column j) has its
centre at x = j, y = i (OpenCV).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pcstrain.errors import InputError


@dataclass
class Camera:
    """Intrinsics K, distortion (k1, k2, p1, p2, k3), extrinsics R, t, image size.

    Parameters
    ----------
    K : (3, 3) array_like
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : (5,) array_like
        Brown distortion coefficients in OpenCV order.
    R : (3, 3) array_like
        World-to-camera rotation.
    t : (3,) array_like
        World-to-camera translation, mm.
    image_size : (int, int)
        (width, height) in pixels.
    """

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    image_size: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        dist = np.asarray(self.dist, dtype=float).ravel()
        if dist.size > 5:
            raise InputError(f"distortion has {dist.size} coefficients; pcstrain uses (k1, k2, p1, p2, k3)")
        self.dist = np.pad(dist, (0, 5 - dist.size))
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
        """Apply lens distortion to normalised coordinates (N, 2)."""
        return distort_normalized(xn, self.dist)

    def undistort(self, xd: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort` by Newton iteration (N, 2) -> (N, 2)."""
        return undistort_normalized(xd, self.dist)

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


def distort_normalized(xn: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """OpenCV's Brown model on normalised coordinates (N, 2)."""
    k1, k2, p1, p2, k3 = dist
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.column_stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])


def undistort_normalized(xd: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort_normalized` by Newton's method with the analytic Jacobian.

    Converges to machine precision in a few iterations for any distortion a real
    lens has; points where the model folds over (no inverse) come back NaN.
    """
    xd = np.ascontiguousarray(np.asarray(xd, dtype=float).reshape(-1, 2))
    if not np.any(dist):
        return xd.copy()
    from pcstrain.camera.undistort import undistort_kernel  # numba loads only when a lens distorts

    return undistort_kernel(xd, np.asarray(dist, dtype=float))
