"""Images of a calibrated rig to 3-D points, frame by frame (the tyre paper's four-image matching).

The reference camera's frame-0 image holds the subsets (material points). Each is
matched to every other camera's frame-0 image (stereo, second order), and in each
later frame to every camera's current image: its own with the settings' order, the
others' second order, starting from a few stereo matches and propagating; the matched
pixels are turned into rays, refracted through the cell when the rig has one, and
intersected by least squares. A point is valid in a frame only if every match
and the intersection succeeded.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICResult, DICSettings, Reference
from pcstrain.errors import InputError
from pcstrain.optics.cell import RAY_OK, camera_fluid_rays
from pcstrain.stereo.matching import feature_seeds
from pcstrain.stereo.triangulate import intersect_rays

#: A match whose ZNCC deficit (1 - ZNCC) exceeds this many times the field's median deficit
#: is a shape-function misfit (grazing views, occlusion edges), not a measurement.
MISFIT_FACTOR = 10.0
#: Matches into another camera are second order: it absorbs the perspective difference of a wide baseline.
CROSS_ORDER = 2
#: Best-textured points whose stereo match starts each later frame's match into that camera.
N_STEREO_SEEDS = 20
#: Feature matches at frame 0 whose rays miss each other by more than this (px) are false.
MAX_FEATURE_REPROJ_PX = 2.0
#: Points whose rays pass further apart than this (RMS, mm) are not an intersection.
MAX_RAY_GAP_MM = 0.5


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
        """A frame whose invalid points carry NaN in every figure, never a number."""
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
    ok = good & (gap < MAX_RAY_GAP_MM)
    return X, gap, reproj, ok


class StereoReconstructor:
    """Prepared on frame 0 (reference subsets, stereo matches); reconstructs any later frame."""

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
        self.reference = Reference.prepare(images0[0], settings, roi)
        self.cross = self.reference.with_order(CROSS_ORDER)
        self.stereo = [self._match(img, features=True, camera=k) for k, img in enumerate(images0[1:], start=1)]
        self.frame0 = self._assemble([None] + self.stereo, own=None)

    def _match(self, image: np.ndarray, stereo: DICResult | None = None, features: bool = False,
               camera: int | None = None) -> DICResult:
        """Own camera: seeds by search. Another camera: from its stereo match's best points, or SIFT
        features (at frame 0, ``camera``, only those whose rays meet the reference camera's)."""
        if not features and stereo is None:
            return self.reference.match(image)
        if features:
            seeds = feature_seeds(self.cross, image, accept=None if camera is None else self._consistent(camera))
        else:
            good = np.flatnonzero(stereo.valid)
            seeds = good[np.argsort(-self.cross.texture[good])[:N_STEREO_SEEDS]]
            seeds = (seeds, stereo.params[seeds])
        return self.cross.match(image, initial=seeds if len(seeds[0]) else None)

    def _consistent(self, camera: int):
        pair = Rig({n: self.rig.cameras[n] for n in (self.rig.names[0], self.rig.names[camera])}, cell=self.rig.cell)

        def accept(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
            _, _, reproj, ok = triangulate_pixels(pair, np.stack([pa, pb]))
            return ok & (reproj < MAX_FEATURE_REPROJ_PX)

        return accept

    def _assemble(self, matches: list[DICResult | None], own: DICResult | None) -> StereoFrame:
        centres = self.reference.grid.centres.astype(float)
        pix = [centres if own is None else _pixels(own)] + [_pixels(m) for m in matches[1:]]
        pixels = np.stack(pix)
        valid = np.ones(len(centres), bool)
        zn = np.ones(len(centres))
        for m in ([own] if own is not None else []) + matches[1:]:
            deficit = 1.0 - m.zncc
            typical = np.median(deficit[m.valid]) if m.valid.any() else 0.0
            valid &= m.valid & (deficit <= MISFIT_FACTOR * typical)
            zn = np.fmin(zn, np.where(m.valid, m.zncc, np.nan))
        X, gap, reproj, ok = triangulate_pixels(self.rig, np.where(valid[None, :, None], pixels, np.nan))
        return StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels)

    def frame(self, images: list[np.ndarray]) -> tuple[StereoFrame, list[DICResult]]:
        """Reconstruct one frame from frame 0's matches alone, so every frame is independent:
        the same result in any order, on any worker, after any resume."""
        if len(images) != len(self.rig.cameras):
            raise InputError(f"{len(images)} images for {len(self.rig.cameras)} cameras")
        matches = [self._match(images[0])]
        for k, stereo in enumerate(self.stereo, start=1):
            matches.append(self._match(images[k], stereo))
            # A large motion defeats the guess from the stereo match: seed from features instead.
            if matches[k].valid.sum() < 0.5 * stereo.valid.sum():
                matches[k] = self._match(images[k], features=True)
        return self._assemble([None] + matches[1:], own=matches[0]), matches
