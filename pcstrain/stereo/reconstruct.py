"""Images of a calibrated rig to 3-D points, frame by frame.

The reference camera's frame-0 image holds the subsets (material points). Each is
matched to every other camera's frame-0 image (stereo, second order), and in each
later frame every camera is matched against its own frame-0 image at those points;
the matched pixels are turned into rays, refracted through the cell when the rig has
one, and intersected. A point is valid in a frame only if every match and the
intersection succeeded.
"""
from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from typing import TypeVar

import numba
import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICResult, DICSettings, NoSeedError, Reference
from pcstrain.dic.ptv import LOST
from pcstrain.dic.roi import Grid
from pcstrain.dic.tracking import displacement_at_offset, reference_at
from pcstrain.errors import InputError
from pcstrain._limits import relative_limit
from pcstrain.stereo.matching import feature_seeds
from pcstrain.stereo.triangulate import triangulate_pixels
from pcstrain.stereo.uncertainty import propagate, tracked_pixel_covariance

#: A match whose ZNCC deficit (1 - ZNCC) exceeds this many times the field's median deficit
#: is a shape-function misfit (grazing views, occlusion edges), not a measurement.
MISFIT_FACTOR = 10.0
#: A ZNCC deficit below this is a good match whatever the field's median (a frame identical to
#: frame 0 correlates to ~1e-16 everywhere, and ten times that is no limit).
MISFIT_FLOOR = 1e-4
#: Matches into another camera are second order: it absorbs the perspective difference of a wide baseline.
CROSS_ORDER = 2
#: Feature matches at frame 0 whose rays miss each other by more than this (px) are false.
MAX_FEATURE_REPROJ_PX = 2.0
#: A point whose reprojection residual exceeds both this (px) and RAY_MISFIT_FACTOR times the
#: frame's median residual is a false match whose rays do not meet; a median this high
#: means the calibration does not fit the images (warned about, points kept).
MAX_REPROJ_PX = 1.0
RAY_MISFIT_FACTOR = 5.0
#: Least Gaussian prefilter (px) of every camera's frames when matched against its own frame 0: the
#: interpolant's sub-pixel error is otherwise a relative strain error where the displacement spans under
#: a pixel (nu at 0.1 % axial strain through the ray-traced cell: +1.4 % bias without, +0.3 % with).
#: The price is precision: on DICe's real static rig the displacement noise is 1.06x what it is without.
TRACK_PREFILTER = 0.8

_T = TypeVar("_T")


@dataclass
class StereoFrame:
    """One frame: points (n, 3) mm, validity, worst ZNCC over the matches, RMS ray gap (mm),
    RMS reprojection residual (px), pixels per camera; with subset DIC also the covariance
    (n, 3, 3) mm^2 of each point, of its displacement from frame 0 (the frame-0 stereo
    match's error is common to both ends and cancels from it), and each camera's pixel
    standard deviations (cameras, n, 2) px; with adaptive subsets the largest subset (n,) px any
    of a point's matches in the frame took; with target dots how each camera found each point
    (cameras, n) (:data:`pcstrain.dic.ptv.MODE_TEXT`: blob-guided DIC, DIC alone where the blob
    was lost, blob centroid; lost where the point is invalid)."""

    points: np.ndarray
    valid: np.ndarray
    zncc: np.ndarray
    ray_gap: np.ndarray
    reproj_px: np.ndarray
    pixels: np.ndarray  # (cameras, n, 2)
    covariance: np.ndarray | None = None
    displacement_covariance: np.ndarray | None = None
    pixel_sigma: np.ndarray | None = None
    subset: np.ndarray | None = None
    track_mode: np.ndarray | None = None

    @classmethod
    def assemble(cls, X: np.ndarray, valid: np.ndarray, zncc: np.ndarray, gap: np.ndarray, reproj: np.ndarray,
                 pixels: np.ndarray, covariances: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 subset: np.ndarray | None = None, track_mode: np.ndarray | None = None) -> "StereoFrame":
        """A frame whose invalid points carry NaN in every figure, never a number (and track mode
        lost in every camera); points whose rays do not meet (reprojection residual far above the
        frame's) are invalid."""
        valid = valid & (reproj <= relative_limit(reproj[valid], RAY_MISFIT_FACTOR, MAX_REPROJ_PX))
        X = np.where(valid[:, None], X, np.nan)
        extra = ()
        if covariances is not None:
            cov, dcov, sigma = covariances
            extra = (np.where(valid[:, None, None], cov, np.nan), np.where(valid[:, None, None], dcov, np.nan),
                     np.where(valid[None, :, None], sigma, np.nan))
        if subset is not None:
            extra = (extra or (None, None, None)) + (np.where(valid, subset, np.nan),)
        frame = cls(X, valid, *(np.where(valid, a, np.nan) for a in (zncc, gap, reproj)), pixels, *extra)
        if track_mode is not None:
            frame.track_mode = np.where(valid[None, :], track_mode, LOST).astype(np.int8)
        return frame


def _side_by_side(tasks: list[Callable[[], _T]]) -> list[_T]:
    """The results of ``tasks`` (the cameras' matches of a frame), run side by side on numba's threads
    shared out among them, one after another where there is one thread. A match propagates in a few
    hundred short parallel waves whose starts and uneven ends cost a fifth of its CPU time on two
    threads; matches of different cameras share nothing and need no waves between them."""
    threads = numba.get_num_threads()
    k = min(len(tasks), threads)
    if k <= 1:
        return [task() for task in tasks]

    def run(task: Callable[[], _T]) -> _T:
        numba.set_num_threads(threads // k)  # this pool thread's own setting
        return task()

    with ThreadPoolExecutor(max_workers=k) as pool:
        return list(pool.map(run, tasks))


def _pixels(res: DICResult) -> np.ndarray:
    return res.centres + np.column_stack([res.u, res.v])


def _largest_subset(results: list[tuple[DICResult, np.ndarray | None]], n: int) -> np.ndarray | None:
    """(n,) largest subset any of (match, its points or None for all) took, NaN where none; None
    without adaptive subsets."""
    if all(res.subset is None for res, _ in results):
        return None
    out = np.full(n, np.nan)
    for res, members in results:
        if res.subset is not None:
            at = slice(None) if members is None else members
            out[at] = np.fmax(out[at], res.subset)
    return out


def _covariance(res: DICResult, n: int, members: np.ndarray | None = None) -> np.ndarray:
    """(n, 2, 2) pixel covariance of a match's points (``members``: the points it holds), NaN elsewhere."""
    out = np.full((n, 2, 2), np.nan)
    if res.covariance is not None:
        out[slice(None) if members is None else members] = res.covariance
    return out


@dataclass
class _CameraView:
    """Another camera's view of the points: its own frame-0 image prepared as a DIC reference
    with subsets at the stereo-matched pixels (nearest integer, the fraction carried by the
    shape function)."""

    reference: Reference
    members: np.ndarray  # indices of the points it holds
    pixels0: np.ndarray  # (m, 2) their sub-pixel positions in its frame-0 image
    offset: np.ndarray  # pixels0 minus the subset centres

    @classmethod
    def prepare(cls, image: np.ndarray, pixels: np.ndarray, valid: np.ndarray, grid: Grid,
                settings: DICSettings) -> "_CameraView":
        ref, members, offset = reference_at(image, pixels, valid, grid, settings)
        return cls(ref, members, pixels[members], offset)

    def match(self, image: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, DICResult]:
        """Pixels (n, 2), validity and ZNCC of all n points in this camera's current image."""
        res = self.reference.match(image, lost_ok=True)
        disp, _ = displacement_at_offset(res, self.offset)
        pixels = np.full((n, 2), np.nan)
        valid = np.zeros(n, bool)
        zncc = np.full(n, np.nan)
        pixels[self.members] = self.pixels0 + disp
        valid[self.members] = res.valid & np.all(np.isfinite(disp), axis=1)
        zncc[self.members] = res.zncc
        return pixels, valid, zncc, res


class StereoReconstructor:
    """Prepared on frame 0 (reference subsets, stereo matches); reconstructs any later frame.

    Frame 0: the reference camera's subsets are matched into every other camera
    (second order, seeded by SIFT features whose rays meet). Later frames: each camera
    is matched against its own frame-0 image (the reference camera on its grid, the
    others at the stereo-matched pixels), so the stereo match's error is common to
    every frame and cancels from displacements; matching the reference image into the
    other cameras' current images instead measured 1.4x the displacement noise on
    DICe's static real rig.

    Parameters
    ----------
    rig : Rig
    images0 : list of (H, W) ndarray
        Frame 0, one image per camera of ``rig``.
    settings : DICSettings
    roi : (H, W) bool ndarray, optional
        In the reference camera's image.
    track_prefilter : float
        Least Gaussian prefilter (px) of each camera's frames when tracked against its own
        frame 0 (:data:`TRACK_PREFILTER`; 0: as ``settings`` say): less sub-pixel bias, a little
        more noise.

    Raises
    ------
    InputError
        When frame 0 has no stereo match.
    """

    def __init__(self, rig: Rig, images0: list[np.ndarray], settings: DICSettings = DICSettings(),
                 roi: np.ndarray | None = None, track_prefilter: float = TRACK_PREFILTER) -> None:
        if len(images0) != len(rig.cameras):
            raise InputError(f"{len(images0)} images for {len(rig.cameras)} cameras")
        for name, cam, img in zip(rig.names, rig.cameras.values(), images0):
            h, w = np.shape(img)
            if (w, h) != cam.image_size:
                raise InputError(f"camera {name}: images are {w}x{h} but calibration.json says "
                                 f"{cam.image_size[0]}x{cam.image_size[1]}")
        self.rig = rig
        self.settings = settings
        track = replace(settings, prefilter_sigma=max(settings.prefilter_sigma, track_prefilter))
        self.reference = Reference.prepare(images0[0], track, roi)
        # Between cameras the images are matched as the settings say (unfiltered by default): one low-pass
        # width in two views of different magnification is not one filter on the surface (on the 360-degree
        # cell rig it misplaced frame-0 points by up to 1 um more); within a camera the views agree.
        cross_ref = Reference.prepare(images0[0], replace(settings, order=CROSS_ORDER), grid=self.reference.grid)
        n = len(self.reference.grid.centres)
        views = [(self.reference.grid.centres.astype(float), np.ones(n, bool), np.ones(n))]
        stereo = [np.zeros((n, 2, 2))]  # the reference camera's subset centres are exact
        cross = []
        warps = [np.broadcast_to(np.eye(2), (n, 2, 2))]
        for k, img in enumerate(images0[1:], start=1):
            seeds = feature_seeds(cross_ref, img, accept=self._consistent(k))
            try:
                res = cross_ref.match(img, initial=seeds if len(seeds[0]) else None)
            except NoSeedError as exc:
                cell = " and its cell block" if rig.cell is not None else ""
                raise InputError(f"camera {rig.names[k]}: the first image matches nothing of camera {rig.names[0]}'s "
                                 f"({exc}); check the ROI and that calibration.json{cell} fits these images") from None
            views.append((_pixels(res), res.valid, res.zncc))
            stereo.append(_covariance(res, n))
            cross.append((res, None))
            _, G = displacement_at_offset(res, np.zeros((n, 2)))
            warps.append(np.eye(2) + G)
        #: (cameras, n, 2, 2) frame-0 pixel covariances and linear parts of the stereo warps.
        self.stereo_covariance, self.stereo_warp = np.stack(stereo), np.stack(warps)
        self.frame0 = self._assemble(views, (self.stereo_covariance, np.zeros_like(self.stereo_covariance)),
                                     _largest_subset(cross, n))
        del cross_ref, cross  # frame 0's alone: not held through the series
        self.views = [_CameraView.prepare(img, self.frame0.pixels[k], self.frame0.valid, self.reference.grid, track)
                      for k, img in enumerate(images0[1:], start=1)]
        for ref in [self.reference] + [v.reference for v in self.views]:
            ref.translation_inverse()  # once here (and the Hessians it needs), shared by every frame and worker
            ref.noise_inflation()

    def _consistent(self, camera: int):
        """Feature matches into ``camera`` at frame 0 whose rays meet the reference camera's."""
        pair = Rig({n: self.rig.cameras[n] for n in (self.rig.names[0], self.rig.names[camera])}, cell=self.rig.cell)

        def accept(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
            _, _, reproj, ok = triangulate_pixels(pair, np.stack([pa, pb]))
            # Relative as well as absolute: an imperfect calibration shifts every true match alike.
            return ok & (reproj <= relative_limit(reproj[ok], RAY_MISFIT_FACTOR, MAX_FEATURE_REPROJ_PX))

        return accept

    def _assemble(self, views: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                  covariances: tuple[np.ndarray, np.ndarray], subset: np.ndarray | None = None) -> StereoFrame:
        """Triangulate (pixels, valid, zncc) per camera; a match correlating far worse than the rest
        of its field is a shape-function misfit and invalid. ``covariances``: pixel covariances of
        the positions ((cameras, n, 2, 2), or (cameras, cameras, n, 2, 2) with the cameras' cross
        terms) and of the displacements from frame 0 ((cameras, n, 2, 2))."""
        pixels = np.stack([v[0] for v in views])
        valid = np.ones(pixels.shape[1], bool)
        zn = np.ones(pixels.shape[1])
        for _, ok, z in views:
            deficit = 1.0 - z
            valid &= ok & (deficit <= relative_limit(deficit[ok], MISFIT_FACTOR, MISFIT_FLOOR))
            zn = np.fmin(zn, np.where(ok, z, np.nan))
        X, gap, reproj, ok, J = triangulate_pixels(self.rig, np.where(valid[None, :, None], pixels, np.nan), True)
        pos, disp = covariances
        own = pos if pos.ndim == 4 else pos[np.arange(len(pos)), np.arange(len(pos))]  # (K, n, 2, 2)
        sigma = np.sqrt(np.diagonal(own, axis1=2, axis2=3))
        return StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels,
                                    (propagate(J, pos), propagate(J, disp), sigma), subset)

    def frame(self, images: list[np.ndarray]) -> tuple[StereoFrame, list[DICResult]]:
        """Reconstruct one frame from frame 0's references alone, so every frame is independent:
        the same result in any order, on any worker, after any resume."""
        if len(images) != len(self.rig.cameras):
            raise InputError(f"{len(images)} images for {len(self.rig.cameras)} cameras")
        n = len(self.reference.grid.centres)
        # A frame that lost the pattern: all invalid.
        own, *others = _side_by_side([partial(self.reference.match, images[0], lost_ok=True)]
                                     + [partial(view.match, img, n) for view, img in zip(self.views, images[1:])])
        views, results = [(_pixels(own), own.valid, own.zncc)], [own]
        temporal = [_covariance(own, n)]
        matched = [(own, None)]
        for view, (pixels, valid, zncc, res) in zip(self.views, others):
            views.append((pixels, valid, zncc))
            results.append(res)
            temporal.append(_covariance(res, n, view.members))
            matched.append((res, view.members))
        disp = np.stack(temporal)
        pos = tracked_pixel_covariance(self.stereo_covariance, self.stereo_warp, disp)
        return self._assemble(views, (pos, disp), _largest_subset(matched, n)), results
