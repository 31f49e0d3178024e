"""Analytic speckle: a continuous sum of Gaussian blobs, rendered under a known mapping.

The pattern is a function of material coordinates, so an image of the surface
deformed by any mapping is exact: each supersample at pixel position x is traced
back to the material point X = W^-1(x) and the pattern evaluated there.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numba
import numpy as np

from pcstrain.synth.render import supersample_offsets

Mapping = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Inverse mapping: current pixel coordinates (x, y) to material coordinates (X, Y)."""


@dataclass
class Speckle:
    """Blob centres and radius in material units, with cell lists for fast evaluation.

    Attributes
    ----------
    centres : (N, 2) ndarray
    radius : float
    cell, origin, starts, order, ncx, ncy
        The cell list (built by :meth:`random` and the other constructors, not by hand).
    """

    centres: np.ndarray
    radius: float
    cell: float
    origin: np.ndarray
    starts: np.ndarray
    order: np.ndarray
    ncx: int
    ncy: int

    @classmethod
    def random(cls, width: float, height: float, radius: float = 1.5, density: float = 0.5,
               seed: int = 0, margin: float = 20.0) -> "Speckle":
        """Blobs of ``radius`` (Gaussian sigma = radius / 1.5) covering ``density`` of the area."""
        rng = np.random.default_rng(seed)
        area = (width + 2 * margin) * (height + 2 * margin)
        n = int(density * area / (np.pi * radius ** 2))
        centres = rng.uniform([-margin, -margin], [width + margin, height + margin], (n, 2))
        return cls.from_centres(centres, radius)

    @classmethod
    def from_centres(cls, centres: np.ndarray, radius: float) -> "Speckle":
        cell = 3.0 * radius
        origin = centres.min(axis=0) - cell
        ij = np.floor((centres - origin) / cell).astype(np.int64)
        ncx, ncy = int(ij[:, 0].max()) + 2, int(ij[:, 1].max()) + 2
        key = ij[:, 1] * ncx + ij[:, 0]
        order = np.argsort(key, kind="stable")
        starts = np.searchsorted(key[order], np.arange(ncx * ncy + 1))
        return cls(np.ascontiguousarray(centres[order]), radius, cell, origin, starts, order, ncx, ncy)

    def evaluate(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Reflectance in [0, 1] at material points: 1 - saturating sum of blobs (dark speckles)."""
        out = np.empty(np.size(X))
        _blob_sum(np.ascontiguousarray(X, np.float64).ravel(), np.ascontiguousarray(Y, np.float64).ravel(),
                  self.centres, self.radius / 1.5, self.cell, self.origin[0], self.origin[1], self.starts,
                  self.ncx, self.ncy, out)
        return np.exp(-out).reshape(np.shape(X))


@numba.njit(parallel=True, cache=True)
def _blob_sum(X, Y, centres, sigma, cell, ox, oy, starts, ncx, ncy, out):
    inv = 1.0 / (2.0 * sigma * sigma)
    for k in numba.prange(X.size):
        cx = int(np.floor((X[k] - ox) / cell))
        cy = int(np.floor((Y[k] - oy) / cell))
        acc = 0.0
        for j in range(cy - 1, cy + 2):
            if j < 0 or j >= ncy:
                continue
            for i in range(cx - 1, cx + 2):
                if i < 0 or i >= ncx:
                    continue
                c = j * ncx + i
                for b in range(starts[c], starts[c + 1]):
                    dx = X[k] - centres[b, 0]
                    dy = Y[k] - centres[b, 1]
                    acc += np.exp(-(dx * dx + dy * dy) * inv)
        out[k] = 2.0 * acc


def render_speckle(speckle: Speckle, width: int, height: int, inverse_map: Mapping | None = None, *,
                   supersample: int = 3, dark: float = 30.0, bright: float = 220.0, noise: float = 1.0,
                   bits: int = 8, rng: np.random.Generator | None = None) -> np.ndarray:
    """Image of the speckle under ``inverse_map`` (identity when None).

    Parameters
    ----------
    speckle : Speckle
    width, height : int
    inverse_map : callable, optional
        Image (x, y) to material coordinates: the warp to apply.
    supersample : int
    dark, bright : float
        Grey levels of the blobs and the background.
    noise : float
    bits : int
    rng : numpy.random.Generator, optional

    Returns
    -------
    (height, width) ndarray
    """
    rng = np.random.default_rng() if rng is None else rng
    ox, oy = supersample_offsets(supersample)
    out = np.empty((height, width))
    rows = max(1, 2_000_000 // (width * supersample * supersample))
    for r0 in range(0, height, rows):
        r1 = min(height, r0 + rows)
        yy, xx = np.mgrid[r0:r1, 0:width].astype(float)
        x = (xx[..., None] + ox).ravel()
        y = (yy[..., None] + oy).ravel()
        if inverse_map is not None:
            x, y = inverse_map(x, y)
        refl = speckle.evaluate(x, y)
        out[r0:r1] = (dark + (bright - dark) * refl).reshape(r1 - r0, width, -1).mean(axis=2)
    if noise > 0:
        out += rng.normal(0.0, noise, out.shape)
    top = 2 ** bits - 1
    return np.clip(np.round(out), 0, top).astype(np.uint8 if bits == 8 else np.uint16)
