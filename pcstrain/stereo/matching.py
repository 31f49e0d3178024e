"""Correspondences between cameras: feature-matched seeds, then subset DIC.

Wide baselines and refraction make one camera's subset look stretched and sheared in
the other, so seeds come from SIFT features: around a subset, the local affine map
between the images (RANSAC over nearby matches) gives a first-order starting guess,
from which IC-GN and reliability-guided propagation take over.
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from pcstrain.dic.engine import Reference
from pcstrain.dic.icgn import n_params


def _u8(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img, float)
    lo, hi = np.percentile(a, [0.5, 99.5])
    return np.clip((a - lo) * 255.0 / max(hi - lo, 1e-9), 0, 255).astype(np.uint8)


#: SIFT runs on tiles of this many px a side (plus :data:`SIFT_APRON` around): its scale space of a
#: whole frame, upsampled 2x, holds ~200 bytes a pixel (over 400 MB at 2 MP).
SIFT_TILE = 512
#: Context around each tile, so a small feature near the tile's edge is found and described as in the
#: whole image (SIFT's descriptor reaches ~10 scales; a speckle feature's scale is a few px).
SIFT_APRON = 48
#: At most this many features per image, the strongest (as SIFT's own ``nfeatures`` keeps them).
MAX_FEATURES = 8000


def _features(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoint positions (k, 2) and descriptors (k, 128) of an 8-bit image, tile by tile.

    Each keypoint is kept by the tile whose core holds it, so none is found twice; of all
    tiles' keypoints the :data:`MAX_FEATURES` strongest are described (in their own tiles).
    """
    sift = cv2.SIFT_create(nfeatures=MAX_FEATURES)
    H, W = image.shape
    tiles, found = [], []
    for y0 in range(0, H, SIFT_TILE):
        for x0 in range(0, W, SIFT_TILE):
            X0, Y0 = max(x0 - SIFT_APRON, 0), max(y0 - SIFT_APRON, 0)
            tile = (X0, Y0, x0 + SIFT_TILE + SIFT_APRON, y0 + SIFT_TILE + SIFT_APRON)
            kps = sift.detect(image[Y0:tile[3], X0:tile[2]], None)
            p = np.array([k.pt for k in kps]).reshape(-1, 2) + (X0, Y0)
            own = np.all((p >= (x0, y0)) & (p < (x0 + SIFT_TILE, y0 + SIFT_TILE)), axis=1)
            tiles.append(tile)
            found += [(-k.response, len(tiles) - 1, k) for k, mine in zip(kps, own) if mine]
    found.sort(key=lambda f: f[0])  # stable: ties keep the tiles' order
    pts, des = [np.zeros((0, 2))], [np.zeros((0, 128), np.float32)]
    for t, (X0, Y0, X1, Y1) in enumerate(tiles):
        kps = [k for _, tt, k in found[:MAX_FEATURES] if tt == t]
        if kps:
            kps, d = sift.compute(image[Y0:Y1, X0:X1], kps)
            pts.append(np.array([k.pt for k in kps]).reshape(-1, 2) + (X0, Y0))
            des.append(d)
    return np.concatenate(pts), np.concatenate(des)


def feature_seeds(reference: Reference, other: np.ndarray, n_seeds: int = 12, ratio: float = 0.75,
                  accept: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Starting guesses (indices, params) for up to ``n_seeds`` subsets from SIFT matches.

    ``accept(pa, pb)`` -> mask keeps only matches consistent with the calibration (their
    rays meet): random speckle gives look-alike features, and a local affine fitted to
    a handful of false matches would seed a wrong solution.
    """
    ka, da = _features(_u8(reference.image))
    kb, db = _features(_u8(other))
    if len(ka) < 8 or len(kb) < 8:
        return np.zeros(0, np.int64), np.zeros((0, n_params(reference.settings.order)))
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [m for m, n2 in (p for p in pairs if len(p) == 2) if m.distance < ratio * n2.distance]
    if len(good) < 8:
        return np.zeros(0, np.int64), np.zeros((0, n_params(reference.settings.order)))
    pa = ka[[m.queryIdx for m in good]] + reference.origin  # the reference image is a crop
    pb = kb[[m.trainIdx for m in good]]
    if accept is not None:
        keep = accept(pa, pb)
        pa, pb = pa[keep], pb[keep]
    centres = reference.grid.centres.astype(float)
    order = np.argsort(-reference.texture)
    s = reference.settings
    radius = 3.0 * s.subset
    idx, params = [], []
    npar = n_params(s.order)
    vi = 3 if s.order == 1 else 6
    for k in order[:: max(1, len(order) // (8 * n_seeds))]:
        near = np.linalg.norm(pa - centres[k], axis=1) < radius
        if near.sum() < 6:
            continue
        A, inl = cv2.estimateAffine2D(pa[near], pb[near], ransacReprojThreshold=2.0)
        if A is None or inl.sum() < 6:
            continue
        c = centres[k]
        mapped = A[:, :2] @ c + A[:, 2]
        p = np.zeros(npar)
        p[0], p[1], p[2] = mapped[0] - c[0], A[0, 0] - 1, A[0, 1]
        p[vi], p[vi + 1], p[vi + 2] = mapped[1] - c[1], A[1, 0], A[1, 1] - 1
        idx.append(k)
        params.append(p)
        if len(idx) >= n_seeds:
            break
    return np.array(idx, np.int64), np.array(params).reshape(-1, npar)
