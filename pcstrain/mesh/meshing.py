"""Constant-strain-triangle meshes of a reference cloud.

Delaunay in a 2-D parameter domain that suits the surface (the best-fit plane of a
patch, the unrolled arc-length/axial domain of a cylinder), then quality filters:
slivers and over-long edges (holes, gaps between regions) are dropped. Coarser
"star" triangles from non-adjacent points (the tyre paper's Fig. 38) trade
resolution for noise.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from pcstrain.errors import InputError

log = logging.getLogger(__name__)

#: Triangles with a smallest angle below this (degrees) are slivers.
MIN_ANGLE_DEG = 15.0
#: Edges longer than this many times the median nearest-neighbour spacing are gaps, not surface.
MAX_EDGE_FACTOR = 3.0


@dataclass(frozen=True)
class Mesh:
    """Triangles (M, 3) indexing the points of the cloud they were built on.

    ``owner`` (M,), when set, names the one point each triangle reports to (star
    meshes); otherwise a point's value is the average over the triangles touching it.
    """

    triangles: np.ndarray
    n_points: int
    owner: np.ndarray | None = None

    def average(self, values: np.ndarray, ok: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Per-point mean of per-triangle ``values`` (M, K) over the triangles with ``ok``.

        Points with no usable triangle get NaN, never a number.
        """
        values = np.asarray(values, float).reshape(len(self.triangles), -1)
        w = (np.ones(len(values)) if weights is None else np.asarray(weights, float)) * ok
        vals = np.where(ok[:, None], values, 0.0)
        if self.owner is not None:
            members = self.owner[:, None]
        else:
            members = self.triangles
        cols = members.shape[1]
        flat = members.ravel()
        wsum = np.bincount(flat, np.repeat(w, cols), minlength=self.n_points)
        out = np.empty((self.n_points, values.shape[1]))
        for k in range(values.shape[1]):
            out[:, k] = np.bincount(flat, np.repeat(vals[:, k] * w, cols), minlength=self.n_points)
        with np.errstate(invalid="ignore", divide="ignore"):
            out /= wsum[:, None]
        out[wsum <= 0] = np.nan
        return out


def _angles_ok(uv: np.ndarray, tri: np.ndarray, min_angle: float) -> np.ndarray:
    a, b, c = uv[tri[:, 0]], uv[tri[:, 1]], uv[tri[:, 2]]
    ok = np.ones(len(tri), bool)
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        u, v = q - p, r - p
        cosang = np.sum(u * v, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1) + 1e-300)
        ok &= np.degrees(np.arccos(np.clip(cosang, -1, 1))) >= min_angle
    return ok


def spacing(uv: np.ndarray) -> float:
    """Median nearest-neighbour distance of 2-D points, over their distinct places: points given twice
    (a cloud joined with itself) would otherwise make it zero and every edge a gap."""
    return _median_gap(np.unique(np.asarray(uv, float), axis=0))


def _median_gap(places: np.ndarray) -> float:
    """Median nearest-neighbour distance of distinct 2-D places."""
    d, _ = cKDTree(places).query(places, k=2)
    return float(np.median(d[:, 1]))


def delaunay_mesh(uv: np.ndarray, valid: np.ndarray | None = None, min_angle: float = MIN_ANGLE_DEG,
                  max_edge_factor: float = MAX_EDGE_FACTOR) -> Mesh:
    """Delaunay triangles of the valid points' parameter coordinates, filtered for quality."""
    uv = np.asarray(uv, float)
    n = len(uv)
    valid = np.all(np.isfinite(uv), axis=1) if valid is None else (np.asarray(valid, bool) & np.all(np.isfinite(uv), axis=1))
    idx = np.flatnonzero(valid)
    if len(idx) < 3:
        raise InputError(f"mesh: {len(idx)} valid points, need at least 3")
    sub = uv[idx]
    if np.linalg.matrix_rank(sub - sub.mean(axis=0), tol=1e-9 * np.ptp(sub).max()) < 2:
        raise InputError("mesh: the points are collinear in the surface, no triangle can be formed")
    tri = idx[Delaunay(sub).simplices]
    places, inverse, counts = np.unique(sub, axis=0, return_inverse=True, return_counts=True)
    if (counts > 1).any():
        # Delaunay meshes one point of each place: the others get no triangle, so no strain.
        lost = np.intersect1d(idx[counts[inverse.ravel()] > 1], np.setdiff1d(idx, tri))
        log.warning("mesh: %d points lie exactly where another one does and get no strain (the first by "
                    "index in the cloud: %s)", len(lost), ", ".join(str(i) for i in lost[:5]))
    h = _median_gap(places)
    edges = np.stack([np.linalg.norm(uv[tri[:, i]] - uv[tri[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
    keep = (edges.max(axis=1) <= max_edge_factor * h) & _angles_ok(uv, tri, min_angle)
    if not keep.any():
        raise InputError("mesh: every triangle failed the quality filters (points too scattered?)")
    return Mesh(np.ascontiguousarray(tri[keep]), n)


def star_mesh(uv: np.ndarray, k: int, valid: np.ndarray | None = None, tolerance: float = 0.35) -> Mesh:
    """Four triangles around every point from neighbours ``k`` spacings away along each axis.

    For each point p the points nearest to p +/- k h e1 and p +/- k h e2 (h the median
    spacing, e1/e2 the parameter axes) are found, and the triangles (p, +e1, +e2),
    (p, +e2, -e1), (p, -e1, -e2), (p, -e2, +e1) formed where both neighbours exist
    within ``tolerance * k * h`` of their targets.
    """
    if k < 1:
        raise InputError(f"`k` must be a whole number >= 1, got {k}")
    uv = np.asarray(uv, float)
    valid = np.all(np.isfinite(uv), axis=1) if valid is None else (np.asarray(valid, bool) & np.all(np.isfinite(uv), axis=1))
    idx = np.flatnonzero(valid)
    if len(idx) < 3:
        raise InputError(f"mesh: {len(idx)} valid points, need at least 3")
    tree = cKDTree(uv[idx])
    h = spacing(uv[idx])
    step = k * h
    nbr = []
    for d in (np.array([step, 0]), np.array([0, step]), np.array([-step, 0]), np.array([0, -step])):
        dist, j = tree.query(uv[idx] + d)
        nbr.append(np.where(dist <= tolerance * step, idx[np.minimum(j, len(idx) - 1)], -1))
    tris = []
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0)):
        ok = (nbr[a] >= 0) & (nbr[b] >= 0)
        tris.append(np.column_stack([idx[ok], nbr[a][ok], nbr[b][ok]]))
    tri = np.concatenate(tris)
    if len(tri) == 0:
        raise InputError(f"mesh: no star triangles at spacing {k} (cloud too small or irregular)")
    return Mesh(np.ascontiguousarray(tri), len(uv), owner=tri[:, 0].copy())
