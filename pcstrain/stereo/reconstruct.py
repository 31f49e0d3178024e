"""Images of a calibrated rig to 3-D points, frame by frame.

The reference camera's frame-0 image holds the subsets (material points). Each is
matched to every other camera's frame-0 image (stereo, second order), and in each
later frame every camera is matched against its own frame-0 image at those points;
the matched pixels are turned into rays, refracted through the cell when the rig has
one, and intersected. A point is valid in a frame only if every match and the
intersection succeeded.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICResult, DICSettings, NoSeedError, Reference
from pcstrain.dic.roi import Grid
from pcstrain.dic.series import displacement_at_offset, reference_at
from pcstrain.errors import InputError
from pcstrain.optics.cell import RAY_OK, camera_fluid_rays
from pcstrain.stereo.matching import feature_seeds
from pcstrain.stereo.triangulate import intersect_rays

#: A match whose ZNCC deficit (1 - ZNCC) exceeds this many times the field's median deficit
#: is a shape-function misfit (grazing views, occlusion edges), not a measurement.
MISFIT_FACTOR = 10.0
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
TRACK_PREFILTER = 0.8


@dataclass
class StereoFrame:
    """One frame: points (n, 3) mm, validity, worst ZNCC over the matches, RMS ray gap (mm),
    RMS reprojection residual (px), pixels per camera."""

    points: np.ndarray
    valid: np.ndarray
    zncc: np.ndarray
    ray_gap: np.ndarray
    reproj_px: np.ndarray
    pixels: np.ndarray  # (cameras, n, 2)


    @classmethod
    def assemble(cls, X: np.ndarray, valid: np.ndarray, zncc: np.ndarray, gap: np.ndarray, reproj: np.ndarray,
                 pixels: np.ndarray) -> "StereoFrame":
        """A frame whose invalid points carry NaN in every figure, never a number; points whose
        rays do not meet (reprojection residual far above the frame's) are invalid."""
        if valid.any():
            limit = max(MAX_REPROJ_PX, RAY_MISFIT_FACTOR * float(np.median(reproj[valid])))
            valid = valid & (reproj <= limit)
        X = np.where(valid[:, None], X, np.nan)
        return cls(X, valid, *(np.where(valid, a, np.nan) for a in (zncc, gap, reproj)), pixels)


def _pixels(res: DICResult) -> np.ndarray:
    return res.centres + np.column_stack([res.u, res.v])


def _footprint(X: np.ndarray, main, neighbour) -> np.ndarray:
    """(M, 3): where the neighbouring pixel's ray passes X's depth, relative to the main ray, across it."""
    def at_depth(o, d):
        return o + np.sum((X - o) * d, axis=-1, keepdims=True) * d

    v = at_depth(neighbour.origins, neighbour.directions) - at_depth(main.origins, main.directions)
    return v - np.sum(v * main.directions, axis=-1, keepdims=True) * main.directions


def triangulate_pixels(rig: Rig, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intersection of every camera's (refracted) ray, refined to the least reprojection error.

    The rays are first intersected by least squares (the triaxial paper's Eq. 2). Then
    each camera's pixel footprint at the point, B (3 x 2, mm per px across the ray,
    from the rays through the neighbouring pixels, so the cell wall's cylindrical-lens
    magnification is included), turns a point's offset w from the ray into a pixel
    error |B+ w|; the point minimising the sum of those squares is found in closed form
    (the first-order reprojection minimiser). Returns points, RMS ray gap (mm), RMS
    reprojection residual (px) and an ok mask.
    """
    rays = [camera_fluid_rays(cam, rig.cell, uv) for cam, uv in zip(rig.cameras.values(), pixels)]
    ok = np.all([r.status == RAY_OK for r in rays], axis=0)
    o = np.stack([r.origins for r in rays])
    d = np.stack([r.directions for r in rays])
    X, _ = intersect_rays(o, d)
    metrics = []
    for cam, uv, r in zip(rig.cameras.values(), pixels, rays):
        B = np.stack([_footprint(X, r, camera_fluid_rays(cam, rig.cell, uv + step))
                      for step in ((1.0, 0.0), (0.0, 1.0))], axis=2)  # (M, 3, 2)
        with np.errstate(invalid="ignore"):
            G = np.transpose(B, (0, 2, 1)) @ B
            det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
            fine = np.isfinite(det) & (det > 0)
            Ginv = np.full_like(G, np.nan)
            Ginv[fine] = np.linalg.inv(G[fine])
        P = B @ Ginv  # (M, 3, 2): w -> pixel error is P^T w
        metrics.append(P @ np.transpose(P, (0, 2, 1)))
    M = np.stack(metrics)  # (K, M, 3, 3)
    A = M.sum(axis=0)
    b = np.einsum("kmij,kmj->mi", M, o)
    good = ok & np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(b), axis=1)
    good[good] = np.abs(np.linalg.det(A[good])) > 1e-12 * np.abs(A[good]).max(axis=(1, 2)) ** 3
    X = np.full_like(X, np.nan)
    X[good] = np.linalg.solve(A[good], b[good][:, :, None])[:, :, 0]
    w = X[None] - o
    reproj = np.sqrt(np.maximum(np.mean(np.einsum("kmi,kmij,kmj->km", w, M, w), axis=0), 0.0))
    perp = w - np.sum(w * d, axis=-1, keepdims=True) * d
    gap = np.sqrt(np.mean(np.sum(perp ** 2, axis=-1), axis=0))
    return X, gap, reproj, good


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
    """

    def __init__(self, rig: Rig, images0: list[np.ndarray], settings: DICSettings = DICSettings(),
                 roi: np.ndarray | None = None) -> None:
        if len(images0) != len(rig.cameras):
            raise InputError(f"{len(images0)} images for {len(rig.cameras)} cameras")
        for name, cam, img in zip(rig.names, rig.cameras.values(), images0):
            h, w = np.shape(img)
            if (w, h) != cam.image_size:
                raise InputError(f"camera {name}: images are {w}x{h} but calibration.json says "
                                 f"{cam.image_size[0]}x{cam.image_size[1]}")
        self.rig = rig
        self.settings = settings
        track = replace(settings, prefilter_sigma=max(settings.prefilter_sigma, TRACK_PREFILTER))
        self.reference = Reference.prepare(images0[0], track, roi)
        # Between cameras the images are matched as the settings say (unfiltered by default): one low-pass
        # width in two views of different magnification is not one filter on the surface (on the 360-degree
        # cell rig it misplaced frame-0 points by up to 1 um more); within a camera the views agree.
        self.cross = Reference.prepare(images0[0], replace(settings, order=CROSS_ORDER), grid=self.reference.grid)
        n = len(self.reference.grid.centres)
        views = [(self.reference.grid.centres.astype(float), np.ones(n, bool), np.ones(n))]
        for k, img in enumerate(images0[1:], start=1):
            seeds = feature_seeds(self.cross, img, accept=self._consistent(k))
            try:
                res = self.cross.match(img, initial=seeds if len(seeds[0]) else None)
            except NoSeedError as exc:
                cell = " and its cell block" if rig.cell is not None else ""
                raise InputError(f"camera {rig.names[k]}: the first image matches nothing of camera {rig.names[0]}'s "
                                 f"({exc}); check the ROI and that calibration.json{cell} fits these images") from None
            views.append((_pixels(res), res.valid, res.zncc))
        self.frame0 = self._assemble(views)
        self.views = [_CameraView.prepare(img, self.frame0.pixels[k], self.frame0.valid, self.reference.grid, track)
                      for k, img in enumerate(images0[1:], start=1)]
        for ref in [self.reference] + [v.reference for v in self.views]:
            ref.hessian_factors()  # once here, shared by every frame and worker

    def _consistent(self, camera: int):
        """Feature matches into ``camera`` at frame 0 whose rays meet the reference camera's."""
        pair = Rig({n: self.rig.cameras[n] for n in (self.rig.names[0], self.rig.names[camera])}, cell=self.rig.cell)

        def accept(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
            _, _, reproj, ok = triangulate_pixels(pair, np.stack([pa, pb]))
            # Relative as well as absolute: an imperfect calibration shifts every true match alike.
            typical = float(np.median(reproj[ok])) if ok.any() else 0.0
            return ok & (reproj <= max(MAX_FEATURE_REPROJ_PX, RAY_MISFIT_FACTOR * typical))

        return accept

    def _assemble(self, views: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> StereoFrame:
        """Triangulate (pixels, valid, zncc) per camera; a match correlating far worse than the rest
        of its field is a shape-function misfit and invalid."""
        pixels = np.stack([v[0] for v in views])
        valid = np.ones(pixels.shape[1], bool)
        zn = np.ones(pixels.shape[1])
        for _, ok, z in views:
            deficit = 1.0 - z
            typical = np.median(deficit[ok]) if ok.any() else 0.0
            valid &= ok & (deficit <= MISFIT_FACTOR * typical)
            zn = np.fmin(zn, np.where(ok, z, np.nan))
        X, gap, reproj, ok = triangulate_pixels(self.rig, np.where(valid[None, :, None], pixels, np.nan))
        return StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels)

    def frame(self, images: list[np.ndarray]) -> tuple[StereoFrame, list[DICResult]]:
        """Reconstruct one frame from frame 0's references alone, so every frame is independent:
        the same result in any order, on any worker, after any resume."""
        if len(images) != len(self.rig.cameras):
            raise InputError(f"{len(images)} images for {len(self.rig.cameras)} cameras")
        own = self.reference.match(images[0], lost_ok=True)  # a frame that lost the pattern: all invalid
        n = len(own.valid)
        views, results = [(_pixels(own), own.valid, own.zncc)], [own]
        for view, img in zip(self.views, images[1:]):
            pixels, valid, zncc, res = view.match(img, n)
            views.append((pixels, valid, zncc))
            results.append(res)
        return self._assemble(views), results
