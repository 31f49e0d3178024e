"""Label a regular grid of dots by (column, row) by growing from a seed dot.

The lattice vectors are re-estimated at every dot, so perspective and the
curvature of a wrapped sheet are followed as long as they change slowly from one
dot to the next. Labels are relative to the seed; fixing them absolutely (and the
grid's orientation) is the caller's job, from marker dots.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial import cKDTree

#: A predicted dot position accepts the nearest blob within this fraction of the local pitch.
CAPTURE = 0.3
_UNSET = -(1 << 30)


def _initial_basis(points: np.ndarray, tree: cKDTree, seed: int) -> tuple[np.ndarray, np.ndarray]:
    _, nn = tree.query(points[seed], k=min(9, len(points)))
    vecs = points[nn[1:]] - points[seed]
    lens = np.linalg.norm(vecs, axis=1)
    e1 = vecs[np.argmin(lens)]
    ok = lens < 2.0 * np.linalg.norm(e1)
    cosines = np.abs(vecs @ e1) / (lens * np.linalg.norm(e1))
    cosines[~ok] = np.inf
    e2 = vecs[np.argmin(cosines)]
    # Right-handed in the image (x right, y down): e1 x e2 > 0.
    if e1[0] * e2[1] - e1[1] * e2[0] < 0:
        e2 = -e2
    return e1, e2


def label_grid(points: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer lattice labels (N, 2) relative to ``points[seed]``, and a mask of the dots reached."""
    points = np.asarray(points, float)
    labels = np.full((len(points), 2), _UNSET, dtype=np.int64)
    if len(points) < 5:
        return np.zeros((len(points), 2), np.int64), np.zeros(len(points), bool)
    tree = cKDTree(points)
    e1, e2 = _initial_basis(points, tree, seed)
    labels[seed] = (0, 0)
    taken = {(0, 0): seed}
    queue = deque([(seed, e1, e2)])
    while queue:
        k, b1, b2 = queue.popleft()
        i, j = labels[k]
        reach = CAPTURE * min(np.linalg.norm(b1), np.linalg.norm(b2))
        for di, dj, step in ((1, 0, b1), (-1, 0, -b1), (0, 1, b2), (0, -1, -b2)):
            target = (i + di, j + dj)
            if target in taken:
                continue
            d, m = tree.query(points[k] + step)
            if d > reach or labels[m, 0] != _UNSET:
                continue
            labels[m] = target
            taken[target] = m
            actual = points[m] - points[k]
            if di:
                queue.append((m, di * actual, b2))
            else:
                queue.append((m, b1, dj * actual))
    reached = labels[:, 0] != _UNSET
    labels[~reached] = 0
    return labels, reached
