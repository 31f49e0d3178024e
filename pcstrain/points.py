"""A time series of 3-D point clouds with stable point ids: what every strain stage consumes.

Frame 0 is the reference. A point that is lost in a frame is flagged invalid there
and its position is NaN; it is never filled in. Its files (points.csv, series.h5) are
read and written by :mod:`pcstrain.io.points_files`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.errors import InputError


@dataclass
class PointSeries:
    """Positions (F, N, 3) in mm for N stable ids over F frames.

    Attributes
    ----------
    ids : (N,) int64
    positions : (F, N, 3) float64, NaN where invalid
    valid : (F, N) bool
    quality : (F, N) float64, e.g. ZNCC (NaN where unknown)
    """

    ids: np.ndarray
    positions: np.ndarray
    valid: np.ndarray
    quality: np.ndarray

    @classmethod
    def from_arrays(cls, positions: np.ndarray, ids: np.ndarray | None = None, valid: np.ndarray | None = None,
                    quality: np.ndarray | None = None) -> "PointSeries":
        """Build a series; validity defaults to "position is finite", and invalid positions become NaN."""
        pos = np.array(positions, dtype=float)
        if pos.ndim == 2:
            pos = pos[None]
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InputError(f"positions must be (frames, points, 3), got shape {np.shape(positions)}")
        F, N, _ = pos.shape
        ids = np.arange(N, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        if ids.shape != (N,) or len(np.unique(ids)) != N:
            raise InputError(f"ids must be {N} distinct integers")
        finite = np.all(np.isfinite(pos), axis=2)
        valid = finite if valid is None else (np.asarray(valid, bool) & finite)
        if valid.shape != (F, N):
            raise InputError(f"valid must have shape ({F}, {N}), got {np.shape(valid)}")
        pos[~valid] = np.nan
        q = np.full((F, N), np.nan) if quality is None else np.array(quality, float).reshape(F, N)
        q[~valid] = np.nan
        return cls(ids, pos, valid, q)

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_points(self) -> int:
        return self.positions.shape[1]

    @property
    def reference(self) -> np.ndarray:
        return self.positions[0]

    def displacements(self) -> np.ndarray:
        """(F, N, 3) displacement from frame 0, NaN where either end is invalid."""
        return self.positions - self.positions[0]
