"""Label a regular grid of dots by (column, row) by growing from a seed dot.

The lattice vectors are re-estimated at every dot, so perspective and the
curvature of a wrapped sheet are followed as long as they change slowly from one
dot to the next. Labels are relative to the seed; fixing them absolutely (and the
grid's orientation) is the caller's job, from marker dots.

Growth can go wrong where the lattice changes quickly (a patch labelled whole steps
off, sheared, or a stray dot far from its label), so the labels are then checked
against the dots' places: each dot's neighbours in the image must follow one local
affine map from label steps to pixel steps. Only dots joined to the seed by such
coherent neighbour links keep their labels; a wrong patch meets the rest only across
incoherent links, so it is cut off and dropped, never handed on.
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: A predicted dot position accepts the nearest blob within this fraction of the local pitch.
CAPTURE = 0.3
_UNSET = -(1 << 30)
#: Nearest neighbours kept per dot for the predictions' look-ups (a 5 x 5 block around it).
_NEIGHBOURS = 25
#: Nearest labelled dots in the image whose label steps a dot's local affine map must fit.
COHERENT_NEIGHBOURS = 12
#: A neighbour fits a dot's local map when its pixel step is within this fraction of the
#: local pitch of the map's step for its label step.
COHERENT_TOLERANCE = 0.2
#: Fewest neighbours that must fit a dot's map (spanning both grid axes) for it to be coherent.
MIN_COHERENT = 6
#: In a lattice of MIN_COHERENT dots or fewer every other labelled dot must fit, and at least this
#: many: one more than the map's three unknowns per pixel coordinate, so that every fit is checked.
MIN_COHERENT_SMALL = 4
#: Fewest dots labelled as a lattice: each fits its map to all the others.
MIN_LATTICE = MIN_COHERENT_SMALL + 1
#: Least fraction of a dot's labelled neighbours that must fit its map: where two maps meet at a
#: kink (a sheared patch), either one fits only part of the neighbours.
COHERENT_FRACTION = 0.8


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
    """Integer lattice labels (N, 2) relative to ``points[seed]``, and a mask of the dots reached and
    labelled coherently with their neighbours (:func:`coherent_with`); the others' labels are 0."""
    points = np.asarray(points, float)
    if len(points) < MIN_LATTICE:
        return np.zeros((len(points), 2), np.int64), np.zeros(len(points), bool)
    tree = cKDTree(points)
    e1, e2 = _initial_basis(points, tree, seed)
    # Each dot's nearest neighbours in one query; the growth looks a prediction up among them.
    near_dist, near_ids = tree.query(points, k=min(_NEIGHBOURS, len(points)))
    # Beyond this distance from a dot its neighbour list may be incomplete (then all dots are searched).
    far = near_dist[:, -1] if len(points) > _NEIGHBOURS else np.full(len(points), np.inf)
    labels = _grow(points, np.ascontiguousarray(near_ids), far, seed, np.asarray(e1, float), np.asarray(e2, float))
    reached = labels[:, 0] != _UNSET
    reached = coherent_with(points, labels, reached, seed)
    labels[~reached] = 0
    return labels, reached


def coherent_with(points: np.ndarray, labels: np.ndarray, reached: np.ndarray, seed: int) -> np.ndarray:
    """Which labelled dots are joined to ``points[seed]`` through coherent neighbour links.

    Parameters
    ----------
    points : (N, 2) array
        All dot centres, px.
    labels : (N, 2) int array
        Their grid labels, where ``reached``.
    reached : (N,) bool array
        Which dots are labelled.
    seed : int
        The dot whose labels the others are relative to.

    Returns
    -------
    (N,) bool ndarray
        A dot's local map (pixel step = c + B label step) is fitted to its labelled ones of
        its :data:`COHERENT_NEIGHBOURS` nearest dots in the image; those off by more than
        :data:`COHERENT_TOLERANCE` of the local pitch are left out and it is fitted again.
        A labelled dot is coherent when at least :data:`MIN_COHERENT` neighbours (in a lattice
        of fewer labelled dots, all the others but never fewer than :data:`MIN_COHERENT_SMALL`)
        and :data:`COHERENT_FRACTION` of its labelled ones fit the map,
        the map puts the dot itself within the tolerance (c), and no unlabelled neighbour lies
        off the map's lattice (rows skipped). A link from a coherent dot to a coherent
        neighbour that fits its map is coherent; the dots reached from the seed over coherent
        links are True.
    """
    n = len(points)
    k = min(COHERENT_NEIGHBOURS, n - 1)
    need = min(MIN_COHERENT, max(int(np.sum(reached)) - 1, MIN_COHERENT_SMALL))
    if k < need:
        return np.zeros(n, bool)
    _, nb = cKDTree(points).query(points, k=k + 1)
    nb = nb[:, 1:]
    dp = points[nb] - points[:, None]
    dl = (labels[nb] - labels[:, None]).astype(float)
    # Affine in the label step with a constant: the constant is where the neighbours put the dot itself.
    X = np.concatenate([np.ones(nb.shape + (1,)), dl], axis=2)
    fit = reached[nb]
    for _ in range(4):  # refit without the neighbours off the map: a patch off by whole steps stays out
        G = np.einsum("nki,nkj->nij", X * fit[..., None], X)
        H = np.einsum("nki,nkj->nij", X * fit[..., None], dp)
        # Label steps on one line do not fix the map (a whole column's offset would pass for a shear).
        good = np.linalg.cond(G) < 1e6
        G[~good] = np.eye(3)
        C = np.linalg.solve(G, H)
        pitch = np.linalg.norm(C[:, 1:], axis=2).min(axis=1)
        off = np.linalg.norm(dp - np.einsum("nki,nij->nkj", X, C), axis=2)
        fit = reached[nb] & good[:, None] & (off <= COHERENT_TOLERANCE * pitch[:, None])
    # An unlabelled neighbour between the map's lattice points: the map skips rows or columns.
    B = np.swapaxes(C[:, 1:], 1, 2)
    good &= np.abs(np.linalg.det(B)) > 1e-6 * pitch ** 2
    B[~good] = np.eye(2)
    step = np.round(np.linalg.solve(B[:, None], (dp - C[:, None, 0])[..., None]))[..., 0]
    stray = np.linalg.norm(dp - C[:, None, 0] - np.einsum("nki,nij->nkj", step, C[:, 1:]), axis=2)
    fits = fit.sum(axis=1)
    ok = (reached & good & (fits >= need) & (fits >= COHERENT_FRACTION * reached[nb].sum(axis=1))
          & (np.linalg.norm(C[:, 0], axis=1) <= COHERENT_TOLERANCE * pitch)
          & ~np.any(~reached[nb] & (stray > COHERENT_TOLERANCE * pitch[:, None]), axis=1))
    link = fit & ok[:, None] & ok[nb]
    rows = np.repeat(np.arange(n), k)[link.ravel()]
    graph = coo_matrix((np.ones(len(rows)), (rows, nb.ravel()[link.ravel()])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    return ok & (comp == comp[seed]) if ok[seed] else np.eye(1, n, seed, dtype=bool)[0]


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
