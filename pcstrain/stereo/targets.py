"""Stereo reconstruction of target-dot membranes: matched by grid label, not by pattern.

Each camera finds the dots of its first image and labels them (column, row) from the
dot nearest its image centre; those labels differ between cameras by a lattice
symmetry and an offset. The one that makes the labelled pairs' rays intersect (the
smallest median ray gap) is the correspondence, so no correlation between the views
is needed to pair them. Each camera then tracks its dots by PTV (``ptv``) or
PTV-guided DIC (``hybrid``, against frame 0 or the previous frame), and every frame is
triangulated from the tracked pixels; each point's tracking mode per camera is kept.

A blob's centroid is not the image of its dot's centre (perspective and refraction
through the wall skew the image, differently in each camera), so the hybrid starts
each other camera at the pixel where subset DIC finds the reference camera's subset
round the dot: both cameras' rays are then of one material point. Plain PTV keeps
the centroids.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Iterable

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.dic.icgn import n_params
from pcstrain.dic.ptv import GUIDE_WINDOW, LOST, Targets, find_targets, target_grid, target_settings, track_targets
from pcstrain.dic.tracking import displacement_at_offset, reference_at
from pcstrain.errors import InputError
from pcstrain.stereo.reconstruct import StereoFrame
from pcstrain.optics.cell import camera_fluid_rays
from pcstrain.stereo.triangulate import intersect_rays, triangulate_pixels

#: The four rotations of a square lattice that keep it right-handed.
_ROTATIONS = [np.array(m) for m in (((1, 0), (0, 1)), ((0, -1), (1, 0)), ((-1, 0), (0, -1)), ((0, 1), (-1, 0)))]
#: Largest label offset searched between cameras, in pitches.
MAX_OFFSET = 12
#: Fewest labelled pairs for a correspondence to count.
MIN_PAIRS = 12


def _pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of equal (column, row) labels in a and b."""
    key = lambda lab: lab[:, 0] * (1 << 20) + lab[:, 1]  # noqa: E731
    _, ia, ib = np.intersect1d(key(a), key(b), return_indices=True)
    return ia, ib


def match_labels(rig: Rig, targets: list[Targets]) -> np.ndarray:
    """(cameras, n) indices into each camera's targets for the n dots every camera sees.

    The reference camera's labels are kept; each other camera's labels are mapped by
    the rotation and offset whose pairs triangulate with the smallest median ray gap.
    """
    ref = targets[0]
    out = [np.arange(len(ref.labels))]
    # Each dot's (refracted) ray once: the candidate labellings only pair them differently.
    rays = [camera_fluid_rays(cam, rig.cell, t.centroids) for cam, t in zip(rig.cameras.values(), targets)]
    for k, other in enumerate(targets[1:], start=1):
        best, most = (np.inf, None), 0
        for rot in _ROTATIONS:
            lab = other.labels @ rot.T
            for dc in range(-MAX_OFFSET, MAX_OFFSET + 1):
                for dr in range(-MAX_OFFSET, MAX_OFFSET + 1):
                    ia, ib = _pairs(ref.labels, lab + (dc, dr))
                    most = max(most, len(ia))
                    if len(ia) < MIN_PAIRS:
                        continue
                    sample = slice(None, None, max(1, len(ia) // 40))
                    a, b = ia[sample], ib[sample]
                    _, gap = intersect_rays(np.stack([rays[0].origins[a], rays[k].origins[b]]),
                                            np.stack([rays[0].directions[a], rays[k].directions[b]]))
                    score = np.nanmedian(gap) if np.isfinite(gap).any() else np.inf
                    if score < best[0]:
                        best = (score, (rot, dc, dr))
        if most < MIN_PAIRS:
            raise InputError(f"camera {rig.names[k]}: its {len(other.labels)} labelled dots pair with at most "
                             f"{most} of camera {rig.names[0]}'s {len(ref.labels)}; a match by label takes {MIN_PAIRS}")
        if best[1] is None:
            raise InputError(f"camera {rig.names[k]}: no labelled pair of its dots has rays that meet camera "
                             f"{rig.names[0]}'s")
        rot, dc, dr = best[1]
        mapped = np.full(len(ref.labels), -1)
        ia, ib = _pairs(ref.labels, other.labels @ rot.T + (dc, dr))
        mapped[ia] = ib
        out.append(mapped)
    index = np.stack(out)
    return index[:, np.all(index >= 0, axis=0)]


def refine_frame0(reference: Targets, image_ref: np.ndarray, other: Targets, image: np.ndarray) -> np.ndarray:
    """Another camera's frame-0 pixels of the material points the reference camera's centroids see.

    Each reference subset round a dot (second-order shape function, as between cameras
    in subset DIC) is matched into ``image`` from the two centroids' offset.

    Parameters
    ----------
    reference, other : Targets
        The same dots, in the same order, in the reference and the other camera.
    image_ref, image : (H, W) ndarray
        Their frame-0 images.

    Returns
    -------
    (n, 2) ndarray
        The match where it lands within :data:`pcstrain.dic.ptv.GUIDE_WINDOW` of the other
        camera's centroid; that centroid elsewhere (the subset does not fit the image, or
        the match failed).
    """
    settings = replace(target_settings(reference), order=2)
    n = len(reference.centroids)
    ref, members, offset = reference_at(np.asarray(image_ref, float), reference.centroids, np.ones(n, bool),
                                        target_grid(reference), settings)
    guess = np.zeros((len(members), n_params(2)))
    guess[:, 0], guess[:, 6] = (other.centroids[members] - reference.centroids[members]).T
    res = ref.match(np.asarray(image, float), guess=guess, lost_ok=True)
    disp, _ = displacement_at_offset(res, offset)
    matched = reference.centroids[members] + disp
    ok = res.valid & (np.linalg.norm(matched - other.centroids[members], axis=1) <= GUIDE_WINDOW)
    out = other.centroids.copy()
    out[members[ok]] = matched[ok]
    return out


def reconstruct_targets(rig: Rig, image_series: list[Iterable[np.ndarray]], first_images: list[np.ndarray],
                        refine: bool = True, roi: np.ndarray | None = None,
                        reference: str = "first") -> list[StereoFrame]:
    """Every frame's 3-D dots: ``image_series[c]`` iterates camera c's frames (its first image included).

    ``roi``: mask of the reference camera's image; dots outside it are not tracked.
    ``reference``: the hybrid's DIC reference (see :func:`pcstrain.dic.ptv.track_targets`).
    Each frame's ``track_mode`` (cameras, n) says how each camera found each point
    (:data:`pcstrain.dic.ptv.MODE_TEXT`).
    """
    targets = [find_targets(img) for img in first_images]
    if roi is not None:
        c = np.round(targets[0].centroids).astype(int)
        inside = roi[c[:, 1], c[:, 0]]
        targets[0] = Targets(targets[0].centroids[inside], targets[0].labels[inside], targets[0].pitch_px)
    index = match_labels(rig, targets)
    matched = [Targets(t.centroids[index[c]], t.labels[index[c]], t.pitch_px) for c, t in enumerate(targets)]
    if refine:
        for c in range(1, len(matched)):
            matched[c] = Targets(refine_frame0(matched[0], first_images[0], matched[c], first_images[c]),
                                 matched[c].labels, matched[c].pitch_px)
    tracks = [track_targets(frames, t, refine=refine, reference=reference) for frames, t in zip(image_series, matched)]
    out = []
    for k in range(len(tracks[0])):
        pixels = np.stack([tr[k].positions for tr in tracks])
        valid = np.all([tr[k].mode != LOST for tr in tracks], axis=0)
        X, gap, reproj, ok = triangulate_pixels(rig, np.where(valid[None, :, None], pixels, np.nan))
        zn = np.fmin.reduce(np.stack([tr[k].zncc for tr in tracks]), axis=0)
        out.append(StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels,
                                        track_mode=np.stack([tr[k].mode for tr in tracks])))
    return out
