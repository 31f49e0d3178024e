"""Virtual gauges on a strain field: strain-window filters, extensometers and point inspectors.

- The strain-window filter (DIC practice's "virtual strain gauge") replaces each
  point's strain by a local estimate over its neighbourhood in the reference
  configuration: a Gaussian-weighted mean (``gaussian``, window = the kernel's
  standard deviation in mm, neighbours out to three of them) or the value at the point
  of a least-squares plane through the strains of its ``N`` nearest points
  (``polynomial``, first order, so a linear strain gradient passes unchanged). The
  window is part of the result, so every output can state it.
- A virtual extensometer is the length between two material points over the frames,
  and its strain (L - L0) / L0, as a clip gauge would read it.
- A point inspector is one material point's displacement and strain over the frames.

Lost points never enter a filter, and a point whose own strain is missing stays missing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pcstrain.errors import InputError

FILTERS = ("gaussian", "polynomial")


@dataclass
class FilteredStrain:
    """Strains (F, N, K) after a strain-window filter, with the window that made them."""

    values: np.ndarray
    kind: str
    window: float

    @property
    def description(self) -> str:
        """The window in words, for every output that carries these strains."""
        if self.kind == "gaussian":
            return f"Gaussian strain window, sigma {self.window:g} mm"
        return f"first-order polynomial strain window over {int(self.window)} points"


def strain_window(reference: np.ndarray, strains: np.ndarray, kind: str, window: float) -> FilteredStrain:
    """Filter every frame's strains over a window of the reference configuration.

    Parameters
    ----------
    reference : (N, 3)
        The points' reference (frame 0) positions, mm; NaN for a point not there.
    strains : (F, N, K)
        Strain components per frame and point, NaN where a point has none.
    kind : "gaussian" or "polynomial"
    window : float
        Gaussian: the kernel's standard deviation, mm. Polynomial: the number of nearest
        points in each fit (at least 3).

    Returns
    -------
    FilteredStrain

    Raises
    ------
    InputError
        On an unknown kind or a window that cannot be used.
    """
    if kind not in FILTERS:
        raise InputError(f"strain filter {kind!r}: choose {' or '.join(FILTERS)}")
    ref = np.asarray(reference, float)
    strains = np.asarray(strains, float)
    ok0 = np.all(np.isfinite(ref), axis=1)
    pts = np.flatnonzero(ok0)
    tree = cKDTree(ref[pts])
    values = np.full_like(strains, np.nan)
    if kind == "gaussian":
        if not (np.isfinite(window) and window > 0):
            raise InputError(f"Gaussian strain window {window}: must be a positive size in mm")
        pairs = tree.query_ball_point(ref[pts], 3.0 * window)
        for row, k in enumerate(pts):
            nb = pts[pairs[row]]
            w = np.exp(-0.5 * np.sum((ref[nb] - ref[k]) ** 2, axis=1) / window ** 2)
            v = strains[:, nb]  # (F, m, K)
            have = np.isfinite(v)
            num = np.sum(np.where(have, v, 0.0) * w[None, :, None], axis=1)
            den = np.sum(have * w[None, :, None], axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                values[:, k] = num / den
    else:
        n = int(window)
        if n != window or n < 3:
            raise InputError(f"polynomial strain window {window}: must be a whole number of points, at least 3")
        n = min(n, len(pts))
        _, near = tree.query(ref[pts], k=n)
        near = pts[np.atleast_2d(near).reshape(len(pts), -1)]
        d = ref[near] - ref[pts][:, None]  # (P, n, 3)
        # Fit in each neighbourhood's own plane (its two principal directions): value at the point = row 0 of pinv.
        _, _, Vt = np.linalg.svd(d - d.mean(axis=1, keepdims=True), full_matrices=False)
        A = np.concatenate([np.ones(near.shape + (1,)), d @ np.swapaxes(Vt[:, :2], 1, 2)], axis=2)  # (P, n, 3)
        weights = np.linalg.pinv(A)[:, 0]  # (P, n)
        v = strains[:, near]  # (F, P, n, K)
        complete = np.all(np.isfinite(v), axis=(2, 3))
        values[:, pts] = np.einsum("pn,fpnk->fpk", weights, np.nan_to_num(v))
        # Neighbourhoods with lost points: fitted on the points they still have.
        for f, row in zip(*np.nonzero(~complete)):
            have = np.all(np.isfinite(v[f, row]), axis=1)
            values[f, pts[row]] = np.nan
            if have.sum() >= 3:
                coef, *_ = np.linalg.lstsq(A[row, have], v[f, row, have], rcond=None)
                values[f, pts[row]] = coef[0]
    values[~np.isfinite(strains)] = np.nan
    return FilteredStrain(values, kind, float(window))


def _index(ids: np.ndarray, point_id: int) -> int:
    hit = np.flatnonzero(ids == point_id)
    if len(hit) == 0:
        raise InputError(f"point id {point_id} is not in the strain field")
    return int(hit[0])


def extensometer(ids: np.ndarray, positions: np.ndarray, id_a: int, id_b: int) -> tuple[np.ndarray, np.ndarray]:
    """Length (F,) mm between material points ``id_a`` and ``id_b`` in every frame, and its strain
    (L - L0) / L0 (NaN where either point is lost); ``positions`` (F, N, 3) of the points ``ids``.

    Raises
    ------
    InputError
        When an id is unknown, both are the same point, or either is lost in frame 0.
    """
    a, b = _index(ids, id_a), _index(ids, id_b)
    if a == b:
        raise InputError(f"extensometer {id_a}:{id_b}: needs two different points")
    length = np.linalg.norm(positions[:, a] - positions[:, b], axis=1)
    if not np.isfinite(length[0]):
        raise InputError(f"extensometer {id_a}:{id_b}: a point is not in the reference frame")
    return length, (length - length[0]) / length[0]


def inspect_point(ids: np.ndarray, positions: np.ndarray, strains: np.ndarray,
                  point_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (F, 3) mm from frame 0 and strains (F, K) of one material point over the frames.

    Raises
    ------
    InputError
        When the id is unknown.
    """
    k = _index(ids, point_id)
    return positions[:, k] - positions[0, k], strains[:, k]
