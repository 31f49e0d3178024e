"""A calibrated rig: named cameras (the first is the reference) and an optional cell."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pcstrain.camera.model import Camera
from pcstrain.errors import InputError


@dataclass(frozen=True)
class Cell:
    """Coaxial circular cylinders of a triaxial cell wall, with refractive indices.

    Parameters
    ----------
    axis_point, axis_dir : (float, float, float)
        A point on the axis and its direction, in the rig's world frame (mm).
    r_inner, r_outer : float
        The wall's inner and outer radius, mm.
    n_outside, n_wall, n_inside : float
        Refractive indices of the air, the wall and the fluid.

    Raises
    ------
    InputError
        Unless 0 < r_inner < r_outer.
    """

    axis_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_dir: tuple[float, float, float] = (0.0, 0.0, 1.0)
    r_inner: float = 45.0
    r_outer: float = 50.0
    n_outside: float = 1.0
    n_wall: float = 1.49
    n_inside: float = 1.33

    def __post_init__(self) -> None:
        if not 0 < self.r_inner < self.r_outer:
            raise InputError(f"cell: need 0 < r_inner < r_outer, got r_inner={self.r_inner}, r_outer={self.r_outer}")
        for name in ("n_outside", "n_wall", "n_inside"):
            if not getattr(self, name) >= 1.0:
                raise InputError(f"cell: {name} must be a refractive index >= 1, got {getattr(self, name)}")
        if not np.linalg.norm(self.axis_dir) > 0:
            raise InputError("cell: axis_dir must be a non-zero vector")


@dataclass
class Rig:
    """Cameras in calibration order (the first listed is the reference camera).

    Parameters
    ----------
    cameras : dict of str to Camera
    rms_px : float, optional
        The calibration's RMS reprojection error, px.
    cell : Cell, optional
        The triaxial cell the cameras look through (None: open air).
    extra : dict
        Further calibration.json keys, kept as read.
    """

    cameras: dict[str, Camera]
    rms_px: float | None = None
    cell: Cell | None = None
    extra: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.cameras)

    @property
    def reference(self) -> Camera:
        return next(iter(self.cameras.values()))

    def baseline(self, a: str | None = None, b: str | None = None) -> float:
        """Distance between two cameras' optical centres (default: the first two), mm."""
        names = self.names
        a = a or names[0]
        b = b or names[1]
        return float(np.linalg.norm(self.cameras[a].center - self.cameras[b].center))


def epipolar_distances(a: Camera, b: Camera, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray:
    """Distance (px) of each of camera ``b``'s points to the epipolar line of its match in camera ``a``.

    Both cameras' points are undistorted first; the line lies in ``b``'s undistorted
    image (its K, no lens distortion), where the distance is measured.

    Parameters
    ----------
    a, b : Camera
        Two cameras in one world frame.
    uv_a, uv_b : (N, 2) array
        Matched pixels, row k of one the image of row k of the other.

    Returns
    -------
    (N,) array
        Point-to-line distances in pixels of camera ``b``.
    """
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    xa = np.column_stack([a.pixels_to_normalized(np.asarray(uv_a, float)), np.ones(len(uv_a))])
    xb = np.column_stack([b.pixels_to_normalized(np.asarray(uv_b, float)), np.ones(len(uv_b))])
    # The line E xa in b's normalized plane, mapped to its undistorted pixels by K^-T.
    lines = (xa @ E.T) @ np.linalg.inv(b.K)
    pix = xb @ b.K.T
    return np.abs(np.sum(lines * pix, axis=1)) / np.hypot(lines[:, 0], lines[:, 1])


def rig_cameras(t: float, Z: float, phi: float, f_px: float, size: tuple[int, int]) -> tuple[Camera, Camera]:
    """The two cameras of a symmetric wide-baseline pair (:mod:`pcstrain.design.layout`): each t/2 to the
    side of the patch centre, Z above it, panned by phi (radians) towards it; f_px focal length, size (w, h) px.
    World: patch centre at the origin, Z up to the cameras."""
    w, h = size
    left, right = (Camera(K=[[f_px, 0, (w - 1) / 2], [0, f_px, (h - 1) / 2], [0, 0, 1]], R=R, t=tv, image_size=size)
                   for R, tv in symmetric_poses(t, Z, phi))
    return left, right


def symmetric_poses(t: float, Z: float, phi: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R, t) world-to-camera of the left and right cameras of :func:`rig_cameras`."""
    out = []
    for side in (-1.0, 1.0):
        centre = np.array([side * t / 2, 0.0, Z])
        # Optical axis: down (-Z) tilted by phi towards the patch centre.
        axis = np.array([-side * np.sin(phi), 0.0, -np.cos(phi)])
        x = np.array([np.cos(phi), 0.0, -side * np.sin(phi)]) * side
        x = x / np.linalg.norm(x)
        R = np.vstack([x, np.cross(axis, x), axis])
        out.append((R, -R @ centre))
    return out
