"""Adaptive subsets: a subset that fails is grown and matched again, as a user would by hand.

A point that did not converge, correlated below the threshold, or has too little
texture is retried with a subset GROWTH px larger, starting from the shape function
of its nearest valid point, until it holds or the subset reaches ``subset_max``.
Too little texture is judged by what the texture gives the match, its predicted
displacement sigma (:mod:`pcstrain.dic.uncertainty`): more than WEAK times the
field's median (a subset holding only a band edge correlates well but leaves the
displacement along the edge free) and more than WEAK_FLOOR_PX (an image matched with
itself agrees to rounding, and its rounding-sized sigmas are no measure of texture).
A larger subset's result replaces the point's when it is valid and, for a point
already valid, more certain. Points propagation never reached (beyond a failed band)
are first tried at the base size. A subset that left the image is not retried (a
larger one leaves it too), nor one that no longer fits in it. Each point keeps the
size of the result it holds.
"""
from __future__ import annotations

import logging
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from pcstrain.dic.icgn import NO_TEXTURE, NOT_CONVERGED, NOT_REACHED, OK, SINGULAR, shift_guess, subset_std
from pcstrain.dic.interpolation import MARGIN
from pcstrain.dic.roi import Grid
from pcstrain._limits import relative_limit

if TYPE_CHECKING:
    from pcstrain.dic.engine import DICResult, Reference

#: Pixels a failed subset grows by on each retry.
GROWTH = 4
#: Solver outcomes a larger subset may fix (OK stands for "converged, correlation too low or texture weak").
RETRIED = (OK, NOT_CONVERGED, NO_TEXTURE, SINGULAR, NOT_REACHED)
#: A valid point whose predicted sigma exceeds this many times the field's median has too little texture.
WEAK = 2.0
#: A predicted sigma below this (px) is never weak texture: a tenth of what the rounding of 8-bit grey
#: levels alone leaves a well-textured subset (noise 0.29 grey, ~1e-3 px measured on noise-free renders),
#: so a pair of different images does not come below it; an image matched with itself does (~1e-9 px), and its
#: rounding-sized sigmas, scattered by orders of magnitude, would otherwise make a third of the field weak.
WEAK_FLOOR_PX = 1e-4


def _worst_sigma(result: "DICResult") -> np.ndarray:
    """Larger of each point's u and v standard deviations (NaN where unknown)."""
    return np.max(result.sigma, axis=1)


def _nearest_valid_guess(result: "DICResult", idx: np.ndarray) -> np.ndarray:
    """Starting warps of points ``idx``: the nearest valid point's shape function moved to them."""
    good = np.flatnonzero(result.valid)
    c = result.centres.astype(float)
    d2 = np.sum((c[idx, None, :] - c[None, good, :]) ** 2, axis=2)
    nearest = good[np.argmin(d2, axis=1)]
    out = np.empty((len(idx), result.params.shape[1]))
    for row, (k, j) in enumerate(zip(idx, nearest)):
        shift_guess(result.params[j], c[k, 0] - c[j, 0], c[k, 1] - c[j, 1], result.order, out[row])
    return out


def grow_failed(reference: "Reference", current: np.ndarray, result: "DICResult") -> "DICResult":
    """``result`` with its failed points retried on ever larger subsets (see the module notes).

    Parameters
    ----------
    reference : Reference
        The prepared reference ``result`` came from; its ``settings.subset_max`` bounds the growth.
    current : ndarray
        The current image ``result`` was matched against.
    result : DICResult

    Returns
    -------
    DICResult
        A new result with ``subset`` (n,) the subset size each point was last matched with.
    """
    s = reference.settings
    n = len(result.valid)
    out = replace(result, params=result.params.copy(), zncc=result.zncc.copy(), valid=result.valid.copy(),
                  status=result.status.copy(), iterations=result.iterations.copy(),
                  covariance=None if result.covariance is None else result.covariance.copy(),
                  subset=np.full(n, s.subset, np.int64))
    H, W = reference.shape
    ox, oy = reference.origin
    h_img, w_img = reference.image.shape
    sigma = _worst_sigma(out)
    limit = relative_limit(sigma[out.valid], WEAK, WEAK_FLOOR_PX)
    # First the points propagation never reached (beyond a failed band) at the base size, then growth.
    for size in range(s.subset, (s.subset_max or 0) + 1, GROWTH):
        if not out.valid.any():
            break
        half = size // 2
        c = out.centres
        edge = half + MARGIN[s.interpolation] + 1
        fits = np.all((c >= edge) & (c < [W - edge, H - edge]), axis=1)
        # The prepared crop must hold the larger subset (prepare sized it for subset_max).
        fits &= np.all((c - half >= [ox, oy]) & (c + half < [ox + w_img, oy + h_img]), axis=1)
        failed = (~out.valid & np.isin(out.status, RETRIED)) | (out.valid & ~(sigma <= limit))
        idx = np.flatnonzero((failed if size > s.subset else ~out.valid & (out.status == NOT_REACHED)) & fits)
        if len(idx) == 0:
            continue
        g = reference.grid
        grid = Grid(c[idx], g.rows[idx], g.cols[idx], g.shape)
        texture = np.empty(len(idx))
        subset_std(reference.image, np.array(reference.origin, np.int64), np.ascontiguousarray(grid.centres), half,
                   texture)
        grown = replace(reference, grid=grid, texture=texture, settings=replace(s, subset=size, subset_max=None),
                        _factors={})
        engine_log = logging.getLogger(type(reference).__module__)
        level = engine_log.level
        engine_log.setLevel(logging.ERROR)  # a retried point that finds no seed stays failed: not news
        try:
            res = grown.match(current, guess=_nearest_valid_guess(out, idx), lost_ok=True)
        finally:
            engine_log.setLevel(level)
        new = _worst_sigma(res)
        better = res.valid & (~out.valid[idx] | (new < sigma[idx]))
        won = idx[better]
        if len(won) == 0:
            continue
        for name in ("params", "zncc", "status", "iterations", "covariance"):
            getattr(out, name)[won] = getattr(res, name)[better]
        out.valid[won] = True
        out.subset[won] = size
        sigma[won] = new[better]
    return out
