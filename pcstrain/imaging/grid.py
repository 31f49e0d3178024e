"""Label a regular grid of dots by (column, row) by growing from a seed dot.

The lattice vectors are re-estimated at every dot, so perspective and the
curvature of a wrapped sheet are followed as long as they change slowly from one
dot to the next. Labels are relative to the seed; fixing them absolutely (and the
grid's orientation) is the caller's job, from marker dots.
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

#: A predicted dot position accepts the nearest blob within this fraction of the local pitch.
CAPTURE = 0.3
_UNSET = -(1 << 30)
#: Nearest neighbours kept per dot for the predictions' look-ups (a 5 x 5 block around it).
_NEIGHBOURS = 25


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
    if len(points) < 5:
        return np.zeros((len(points), 2), np.int64), np.zeros(len(points), bool)
    tree = cKDTree(points)
    e1, e2 = _initial_basis(points, tree, seed)
    # Each dot's nearest neighbours in one query; the growth looks a prediction up among them.
    near_dist, near_ids = tree.query(points, k=min(_NEIGHBOURS, len(points)))
    # Beyond this distance from a dot its neighbour list may be incomplete (then all dots are searched).
    far = near_dist[:, -1] if len(points) > _NEIGHBOURS else np.full(len(points), np.inf)
    labels = _grow(points, np.ascontiguousarray(near_ids), far, seed, np.asarray(e1, float), np.asarray(e2, float))
    reached = labels[:, 0] != _UNSET
    labels[~reached] = 0
    return labels, reached


@numba.njit(cache=True)
def _nearest(points, ids, p):
    best, arg = np.inf, -1
    for m in ids:
        d = (points[m, 0] - p[0]) ** 2 + (points[m, 1] - p[1]) ** 2
        if d < best:
            best, arg = d, m
    return np.sqrt(best), arg


@numba.njit(cache=True)
def _slot(table, key):
    """Open addressing: the slot holding ``key``, or the empty slot where it belongs."""
    mask = len(table) - 1
    h = (key * 0x7FEB352D) & mask
    while table[h] != _UNSET and table[h] != key:
        h = (h + 1) & mask
    return h


@numba.njit(cache=True)
def _owner(table, owners, i, j):
    """The dot labelled (i, j), or -1."""
    h = _slot(table, (i << 32) ^ (j & 0xFFFFFFFF))
    return owners[h] if table[h] != _UNSET else -1


@numba.njit(cache=True)
def _claim(table, owners, i, j, m):
    key = (i << 32) ^ (j & 0xFFFFFFFF)
    h = _slot(table, key)
    table[h] = key
    owners[h] = m


@numba.njit(cache=True, nogil=True)
def _grow(points, near_ids, far, seed, e1, e2):
    """Breadth-first growth from ``seed``: each labelled dot predicts its four neighbours one local
    lattice step away and takes the nearest unlabelled dot within :data:`CAPTURE` of the local pitch.

    A new dot's vector along its step is the step itself; its vector across is measured to a
    labelled neighbour across where there is one, else inherited. An inherited vector goes stale
    where a wide lens squeezes the grid quickly, until a short diagonal passes for a grid axis and a
    patch of dots is labelled sheared by whole steps.
    """
    n = len(points)
    everyone = np.arange(n)
    labels = np.full((n, 2), _UNSET, np.int64)
    size = 1 << int(np.ceil(np.log2(4 * n + 4)))
    taken = np.full(size, _UNSET, np.int64)  # a hash map of labels to the dots holding them
    owners = np.full(size, -1, np.int64)
    queue = np.empty(n, np.int64)
    basis = np.empty((n, 2, 2))
    labels[seed] = (0, 0)
    _claim(taken, owners, 0, 0, seed)
    queue[0] = seed
    basis[seed, 0], basis[seed, 1] = e1, e2
    head, tail = 0, 1
    steps = np.array(((1, 0), (-1, 0), (0, 1), (0, -1)))
    while head < tail:
        k = queue[head]
        head += 1
        b1, b2 = basis[k, 0].copy(), basis[k, 1].copy()
        l1, l2 = np.hypot(b1[0], b1[1]), np.hypot(b2[0], b2[1])
        reach = CAPTURE * min(l1, l2)
        ids = near_ids[k] if far[k] >= max(l1, l2) + reach else everyone
        for s in range(4):
            di, dj = steps[s]
            ti, tj = labels[k, 0] + di, labels[k, 1] + dj
            if _owner(taken, owners, ti, tj) >= 0:
                continue
            d, m = _nearest(points, ids, points[k] + di * b1 + dj * b2)
            if d > reach or labels[m, 0] != _UNSET:
                continue
            labels[m, 0], labels[m, 1] = ti, tj
            _claim(taken, owners, ti, tj, m)
            actual = points[m] - points[k]
            basis[m, 0] = di * actual if di else b1
            basis[m, 1] = dj * actual if dj else b2
            # The vector across the step, measured where a neighbour across is labelled already.
            for o in (1, -1):
                c = _owner(taken, owners, ti + o * abs(dj), tj + o * abs(di))
                if c >= 0:
                    basis[m, 1 if di else 0] = o * (points[c] - points[m])
                    break
            queue[tail] = m
            tail += 1
    return labels
