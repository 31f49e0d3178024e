"""Render a textured surface into a camera by exact back-projection and supersampling.

Every sub-pixel sample is back-projected through the full camera model (distortion
included) and intersected with the surface; the pattern is evaluated there as a
continuous function, so the image carries no interpolation error of its own.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from pcstrain.camera.model import Camera
from pcstrain.optics.cell import cylinder_hit

Pattern = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Reflectance in [0, 1] as a function of surface coordinates (a, b) in mm (NaN: off the sheet)."""


class Surface(Protocol):
    def intersect(self, origin: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray parameter s (NaN for a miss) and surface coordinates (a, b) of each ray's first hit."""


@dataclass
class Plane:
    """The plane ``X = R @ [a, b, 0] + t``."""

    R: np.ndarray
    t: np.ndarray

    def intersect(self, origin, d):
        R = np.asarray(self.R, float)
        n = R[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((self.t - origin) @ n) / (d @ n)
        s = np.where(s > 0, s, np.nan)
        rel = origin + d * s[:, None] - self.t
        ab = rel @ R[:, :2]
        return s, ab[:, 0], ab[:, 1]


@dataclass
class CylinderSheet:
    """The outside of a circular cylinder about the world Z axis.

    Surface coordinates: a = radius * (theta - theta0) along the arc
    (counter-clockwise seen from +Z), b = z - z0.
    """

    radius: float
    theta0: float = 0.0
    z0: float = 0.0

    def intersect(self, origin, d):
        s = cylinder_hit(origin, d, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), self.radius)  # the near, outward face
        s = np.where(s > 0, s, np.nan)
        X = origin + d * s[:, None]
        theta = np.arctan2(X[:, 1], X[:, 0])
        dtheta = np.angle(np.exp(1j * (theta - self.theta0)))
        return s, self.radius * dtheta, X[:, 2] - self.z0


def supersample_offsets(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel sample offsets (n*n each) on a rotated grid: every sample has a distinct x
    and a distinct y, so an edge aligned with the pixels is resolved in 1/n^2 px steps, not 1/n."""
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    return ((i + (j + 0.5) / n) / n - 0.5).ravel(), ((j + (i + 0.5) / n) / n - 0.5).ravel()


def render(camera: Camera, surface: Surface, pattern: Pattern, *, supersample: int = 3,
           dark: float = 30.0, bright: float = 220.0, background: float = 90.0, noise: float = 0.5,
           bits: int = 8, rng: np.random.Generator | None = None, rows_per_chunk: int = 64,
           box: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Ray-trace a camera's image of a surface carrying a pattern.

    Parameters
    ----------
    camera : Camera
    surface : Surface
        Anything that intersects rays (a plane, a cylinder, a surface through the cell).
    pattern : callable
        Material coordinates to grey level.
    supersample : int
    dark, bright, background, noise : float
        Grey levels and noise.
    bits : int
    rng : numpy.random.Generator, optional
    rows_per_chunk : int
        Image rows traced at once (memory).
    box : (int, int, int, int), optional
        x0, y0, x1, y1: trace only these pixels (the rest is background).

    Returns
    -------
    (H, W) ndarray
    """
    rng = np.random.default_rng() if rng is None else rng
    w, h = camera.image_size
    x0, y0, x1, y1 = (0, 0, w, h) if box is None else (max(0, box[0]), max(0, box[1]), min(w, box[2]), min(h, box[3]))
    ox, oy = supersample_offsets(supersample)
    out = np.full((h, w), float(background))
    for r0 in range(y0, y1, rows_per_chunk):
        r1 = min(y1, r0 + rows_per_chunk)
        yy, xx = np.mgrid[r0:r1, x0:x1].astype(float)
        u = (xx[..., None] + ox).ravel()
        v = (yy[..., None] + oy).ravel()
        origin, d = camera.rays(np.column_stack([u, v]))
        s, a, b = surface.intersect(origin, d)
        with np.errstate(invalid="ignore"):
            refl = pattern(a, b)
        hit = np.isfinite(s) & np.isfinite(refl)
        val = np.where(hit, dark + (bright - dark) * np.nan_to_num(refl), background)
        out[r0:r1, x0:x1] = val.reshape(r1 - r0, x1 - x0, -1).mean(axis=2)
    out += rng.normal(0.0, noise, out.shape)
    top = 2 ** bits - 1
    return np.clip(np.round(out), 0, top).astype(np.uint8 if bits == 8 else np.uint16)
