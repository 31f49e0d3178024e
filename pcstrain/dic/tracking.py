"""Tracking a series of images: the first frame as reference, or reference updating.

``first``: every frame is matched against frame 0 (each frame's result starts the
next). ``previous``: frame k is matched against frame k-1 and displacements are
accumulated back to frame 0 (for large deformation). ``auto``: frame 0 until the
median ZNCC falls below a threshold, then the reference moves to the last good
frame. With an updated reference, subsets sit at the integer pixel nearest each
material point and the point's fractional offset is carried by the subset's shape
function; deformation gradients are composed, so strains stay relative to frame 0.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from pcstrain.dic.engine import DICResult, DICSettings, Reference
from pcstrain.dic.interpolation import MARGIN
from pcstrain.dic.roi import Grid
from pcstrain.errors import InputError

log = logging.getLogger(__name__)


@dataclass
class FrameResult:
    """Material points in one frame: position (n, 2) px, displacement gradient (n, 2, 2) from frame 0."""

    frame: int
    positions: np.ndarray
    gradient: np.ndarray
    zncc: np.ndarray
    valid: np.ndarray
    reference_frame: int

    origin: np.ndarray

    @property
    def displacement(self) -> np.ndarray:
        """(n, 2) displacement from frame 0, px (NaN where lost)."""
        return self.positions - self.origin


def displacement_at_offset(res: DICResult, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement at each point's offset from its subset centre, and the 2x2 gradient."""
    p = res.params
    if res.order == 1:
        u = p[:, 0] + p[:, 1] * offset[:, 0] + p[:, 2] * offset[:, 1]
        v = p[:, 3] + p[:, 4] * offset[:, 0] + p[:, 5] * offset[:, 1]
        G = np.stack([np.stack([p[:, 1], p[:, 2]], 1), np.stack([p[:, 4], p[:, 5]], 1)], 1)
    else:
        dx, dy = offset[:, 0], offset[:, 1]
        u = p[:, 0] + p[:, 1] * dx + p[:, 2] * dy + 0.5 * p[:, 3] * dx ** 2 + p[:, 4] * dx * dy + 0.5 * p[:, 5] * dy ** 2
        v = p[:, 6] + p[:, 7] * dx + p[:, 8] * dy + 0.5 * p[:, 9] * dx ** 2 + p[:, 10] * dx * dy + 0.5 * p[:, 11] * dy ** 2
        G = np.stack([np.stack([p[:, 1] + p[:, 3] * dx + p[:, 4] * dy, p[:, 2] + p[:, 4] * dx + p[:, 5] * dy], 1),
                      np.stack([p[:, 7] + p[:, 9] * dx + p[:, 10] * dy, p[:, 8] + p[:, 10] * dx + p[:, 11] * dy], 1)], 1)
    return np.column_stack([u, v]), G


def reference_at(image: np.ndarray, positions: np.ndarray, valid: np.ndarray, grid: Grid,
                 settings: DICSettings) -> tuple[Reference, np.ndarray, np.ndarray]:
    """A reference on ``image`` for material points at sub-pixel ``positions`` (n, 2).

    Subsets sit at the nearest integer pixels of the valid points whose subset fits in
    the image, keeping ``grid``'s topology; returns the reference, those points' indices
    and their sub-pixel offsets from the subset centres (carried by the shape function).
    """
    h, w = np.shape(image)
    margin = settings.half + MARGIN[settings.interpolation] + 1
    inside = valid & np.all((positions >= margin) & (positions < [w - margin, h - margin]), axis=1)
    members = np.flatnonzero(inside)
    centres = np.round(positions[members]).astype(np.int64)
    ref = Reference.prepare(image, settings, grid=Grid(centres, grid.rows[members], grid.cols[members], grid.shape))
    return ref, members, positions[members] - centres


def track_series(frames: Iterable[np.ndarray], settings: DICSettings = DICSettings(), roi: np.ndarray | None = None,
                 reference: str = "first", auto_zncc: float = 0.95,
                 progress: Callable[[int], None] | None = None,
                 start: tuple[np.ndarray, np.ndarray, Grid] | None = None) -> list[FrameResult]:
    """Track the grid of frame 0's subsets through every frame; a lost point stays lost.

    Parameters
    ----------
    frames : iterable of (H, W) ndarray
        Frame 0 first.
    settings : DICSettings
    roi : (H, W) bool ndarray, optional
    reference : str
        ``first`` (every frame against frame 0), ``previous`` (frame to frame) or ``auto``
        (frame 0 until the ZNCC falls below ``auto_zncc``).
    auto_zncc : float
    progress : callable, optional
        Called with each frame index done.
    start : (positions (n, 2), valid (n,), grid), optional
        Track these material points instead, at sub-pixel positions in frame 0 (e.g. where
        a stereo match put another camera's view of a grid), keeping ``grid``'s topology.

    Returns
    -------
    list of FrameResult
        One per frame.

    Raises
    ------
    InputError
        On an unknown ``reference`` or images of different sizes.
    """
    return list(iter_track(frames, settings, roi, reference, auto_zncc, progress, start))


def iter_track(frames: Iterable[np.ndarray], settings: DICSettings = DICSettings(), roi: np.ndarray | None = None,
               reference: str = "first", auto_zncc: float = 0.95, progress: Callable[[int], None] | None = None,
               start: tuple[np.ndarray, np.ndarray, Grid] | None = None) -> Iterator[FrameResult]:
    """:func:`track_series` one frame at a time (frame 0 first), holding only the last frame."""
    if reference not in ("first", "previous", "auto"):
        raise InputError(f"`reference` {reference!r}: choose first, previous or auto")
    it = iter(frames)
    try:
        img0 = np.asarray(next(it), float)
    except StopIteration:
        raise InputError("no frames to track") from None
    if start is None:
        ref = Reference.prepare(img0, settings, roi)
        grid0 = ref.grid
        origin = grid0.centres.astype(float)
        valid0 = np.ones(len(origin), bool)
    else:
        origin, valid0, grid0 = np.asarray(start[0], float), np.asarray(start[1], bool), start[2]
        origin = np.where(valid0[:, None], origin, np.nan)
    n = len(origin)
    eye = np.broadcast_to(np.eye(2), (n, 2, 2))
    grad0 = np.where(valid0[:, None, None], np.zeros((n, 2, 2)), np.nan)
    last = FrameResult(0, origin.copy(), grad0, np.where(valid0, 1.0, np.nan), valid0, 0, origin)
    yield last
    # Sub-pixel starting points need a reference built on them at frame 1.
    ref_frame, prev_img = (0 if start is None else -1), img0
    active = np.arange(n)  # material points the current reference tracks
    ref_pos, ref_F, ref_offset = origin.copy(), eye.copy(), np.zeros((n, 2))
    guess = None
    for k, img in enumerate(it, start=1):
        img = np.asarray(img, float)
        if img.shape != img0.shape:
            raise InputError(f"frame {k}: image is {img.shape[1]}x{img.shape[0]}, frame 0 is {img0.shape[1]}x{img0.shape[0]}")
        update = (reference == "previous" and ref_frame != k - 1) or ref_frame < 0
        if not update:
            res = ref.match(img, guess=guess)
            update = (reference == "auto" and ref_frame != k - 1 and res.valid.any()
                      and np.median(res.zncc[res.valid]) < auto_zncc)
        if update:
            prev = last
            ref, active, ref_offset = reference_at(prev_img, prev.positions, prev.valid, grid0, settings)
            if len(active) == 0:
                raise InputError(f"frame {k}: every point is lost, nothing left to track")
            ref_frame = k - 1 if reference != "first" else 0
            ref_pos, ref_F = prev.positions[active], eye[active] + prev.gradient[active]
            log.info("frame %d: reference moved to frame %d", k, ref_frame)
            res = ref.match(img)
        disp, G = displacement_at_offset(res, ref_offset)
        ok = res.valid & np.all(np.isfinite(disp), axis=1)
        pos = np.full((n, 2), np.nan)
        grad = np.full((n, 2, 2), np.nan)
        zn = np.full(n, np.nan)
        pos[active[ok]] = ref_pos[ok] + disp[ok]
        grad[active[ok]] = (eye[: ok.sum()] + G[ok]) @ ref_F[ok] - eye[: ok.sum()]
        zn[active[ok]] = res.zncc[ok]
        valid = np.zeros(n, bool)
        valid[active[ok]] = True
        valid &= last.valid
        pos[~valid] = np.nan
        grad[~valid] = np.nan
        last = FrameResult(k, pos, grad, zn, valid, ref_frame, origin)
        yield last
        guess = res.params
        prev_img = img
        if progress:
            progress(k)
