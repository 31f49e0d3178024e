"""PTV-DIC hybrid tracking of target dots (the triaxial paper, sections 2.3-2.4).

Targets are found in frame 0 as binary blobs (Otsu threshold, connected components)
with sub-pixel centroids, and labelled by row and column. In each later frame every
target is predicted from its last motion, matched to the nearest blob, and the blob
centroid's displacement guides a sub-pixel DIC solve on the grey levels; the DIC
result is accepted only within +-1 px of that guide. Where no blob is found (lost in
a wrinkle), DIC alone continues from the previous position, and the point says so.
The DIC reference is frame 0 (``first``) or, for deformations too large for one match,
the previous frame at the previous positions (``previous``), the displacements then
accumulated, so each step's matching error adds to the next (a random walk over the
steps, plus any bias per step).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy.spatial import cKDTree

from pcstrain.dic.engine import DICSettings
from pcstrain.dic.icgn import n_params
from pcstrain.dic.roi import Grid
from pcstrain.dic.tracking import displacement_at_offset, reference_at
from pcstrain.errors import InputError
from pcstrain.imaging.blobs import detect_dots
from pcstrain.imaging.grid import MIN_LATTICE, label_grid

log = logging.getLogger(__name__)

#: Per-point tracking mode in a frame.
LOST, PTV_DIC, DIC_ONLY, PTV_ONLY = 0, 1, 2, 3
MODE_TEXT = {LOST: "lost", PTV_DIC: "blob + DIC", DIC_ONLY: "DIC only (no blob)", PTV_ONLY: "blob centroid"}

#: Fewest of the detected dots that must fall on one lattice for the image to be a target membrane.
MIN_LATTICE_FRACTION = 0.5
#: Dots tried in turn as the seed of the labels, nearest the seed pixel first: a dot with no neighbour
#: across its nearest one (the stem of a T of five targets) takes a diagonal for a grid axis. Each try
#: is one growth of the labels over every dot.
SEEDS_TRIED = 5
#: The DIC result must stay within this distance (px) of the blob centroid guide.
GUIDE_WINDOW = 1.0


@dataclass
class Targets:
    """Targets of frame 0: centroids (n, 2) px and grid labels (n, 2) (column, row)."""

    centroids: np.ndarray
    labels: np.ndarray
    pitch_px: float


def find_targets(image: np.ndarray, seed: tuple[float, float] | None = None, min_area: float = 6.0) -> Targets:
    """The target dots of frame 0, with (column, row) grid labels.

    Parameters
    ----------
    image : (H, W) ndarray
    seed : (float, float), optional
        Labels count from the dot nearest this pixel (default: the image centre), or from the
        next nearest where that dot's growth does not take (up to :data:`SEEDS_TRIED` dots).
    min_area : float
        Smallest blob area, px².

    Returns
    -------
    Targets

    Raises
    ------
    InputError
        When too few dots are found or they form no grid.
    """
    blobs = detect_dots(image, min_area=min_area)
    if len(blobs.areas) < MIN_LATTICE:
        raise InputError(f"PTV: found {len(blobs.areas)} target dots, need at least {MIN_LATTICE}")
    h, w = np.shape(image)
    seed_xy = np.array([w / 2, h / 2]) if seed is None else np.asarray(seed, float)
    for k in np.argsort(np.linalg.norm(blobs.centroids - seed_xy, axis=1), kind="stable")[:SEEDS_TRIED]:
        labels, reached = label_grid(blobs.centroids, int(k))
        if reached.mean() >= MIN_LATTICE_FRACTION:
            break
    else:
        raise InputError(f"PTV: only {int(reached.sum())} of {len(reached)} dots form a regular grid; the image does not "
                         f"look like a target-dot membrane (use `mode` dic for speckle)")
    d, _ = cKDTree(blobs.centroids).query(blobs.centroids, k=2)
    return Targets(blobs.centroids[reached], labels[reached], float(np.median(d[:, 1])))


def target_settings(targets: Targets) -> DICSettings:
    """The hybrid's DIC settings: subsets of about two dot spacings, so each holds several dots."""
    return DICSettings(subset=max(11, int(2 * targets.pitch_px) | 1))


def target_grid(targets: Targets) -> Grid:
    """The targets' subset grid: nearest pixels, rows and columns from their labels."""
    lab = targets.labels
    return Grid(np.round(targets.centroids).astype(np.int64), lab[:, 1] - lab[:, 1].min(), lab[:, 0] - lab[:, 0].min(),
                (int(np.ptp(lab[:, 1])) + 1, int(np.ptp(lab[:, 0])) + 1))


@dataclass
class PTVFrame:
    positions: np.ndarray  # (n, 2), NaN where lost
    mode: np.ndarray  # (n,) LOST / PTV_DIC / DIC_ONLY
    zncc: np.ndarray


def track_targets(frames: Iterable[np.ndarray], targets: Targets, settings: DICSettings | None = None,
                  capture: float = 0.3, refine: bool = True, reference: str = "first") -> list[PTVFrame]:
    """Track ``targets`` (found in the first frame) through the frames; a lost target stays lost.

    Parameters
    ----------
    frames : iterable of (H, W) ndarray
    targets : Targets
        From :func:`find_targets` on the first frame.
    settings : DICSettings, optional
    capture : float
        How far a blob may lie from a target's predicted position, in dot spacings.
    refine : bool
        True: blob-guided DIC (hybrid); False: plain PTV, a target is its blob's centroid
        and lost where no blob is found.
    reference : str
        The DIC reference of the hybrid: ``first`` (frame 0) or ``previous`` (the last frame
        at the targets' last positions, displacements accumulated).

    Returns
    -------
    list of PTVFrame
        One per frame.

    Raises
    ------
    InputError
        On an unknown ``reference``.
    """
    if reference not in ("first", "previous"):
        raise InputError(f"`reference` {reference!r}: choose first or previous")
    settings = settings or target_settings(targets)
    frames = iter(frames)
    ref_img = np.asarray(next(frames), float)
    n = len(targets.centroids)
    grid = target_grid(targets)
    npar = n_params(settings.order)
    vi = 3 if settings.order == 1 else 6
    out = [PTVFrame(targets.centroids.copy(), np.full(n, PTV_DIC), np.ones(n))]
    last = targets.centroids.copy()
    velocity = np.zeros((n, 2))
    # The DIC reference: its image's subsets at the members' nearest pixels, each member's
    # position there and its offset from its subset centre (carried by the shape function).
    ref = members = ref_pos = offset = None
    prev_params = np.zeros((n, npar))  # the last match's warp: the total (first) or the last step (previous)
    for k, img in enumerate(frames, start=1):
        img = np.asarray(img, float)
        blobs = detect_dots(img)
        predicted = last + velocity
        alive = np.all(np.isfinite(last), axis=1)
        if not refine:
            pos = np.full((n, 2), np.nan)
            mode = np.full(n, LOST)
            if len(blobs.areas):
                d, j = cKDTree(blobs.centroids).query(np.nan_to_num(predicted, nan=-1e9))
                hit = (d <= capture * targets.pitch_px) & alive
                pos[hit] = blobs.centroids[j[hit]]
                mode[hit] = PTV_ONLY
            velocity = np.where(np.isfinite(pos), pos - last, 0.0)
            last = pos
            out.append(PTVFrame(pos, mode, np.full(n, np.nan)))  # no correlation in plain PTV
            continue
        if ref is None or reference == "previous":
            ref, members, offset = reference_at(ref_img, last, alive, grid, settings)
            ref_pos = last[members]
            if reference == "previous" and len(members):
                log.info("frame %d: hybrid reference moved to frame %d", k, k - 1)
        pos = np.full((n, 2), np.nan)
        mode = np.full(n, LOST)
        zncc = np.full(n, np.nan)
        if len(members):
            guess = prev_params[members]
            mode[members] = DIC_ONLY
            hit = np.zeros(len(members), bool)
            if len(blobs.areas):
                d, j = cKDTree(blobs.centroids).query(np.nan_to_num(predicted[members], nan=-1e9))
                hit = d <= capture * targets.pitch_px
                guess[hit] = 0.0
                guess[hit, 0], guess[hit, vi] = (blobs.centroids[j[hit]] - ref_pos[hit]).T
                mode[members[hit]] = PTV_DIC
            res = ref.match(img, guess=guess, lost_ok=True)
            disp, _ = displacement_at_offset(res, offset)
            off_guide = hit & (np.linalg.norm(disp - guess[:, [0, vi]], axis=1) > GUIDE_WINDOW)
            # Once lost, never re-found: against frame 0 a lost target's subset is still there.
            ok = res.valid & np.all(np.isfinite(disp), axis=1) & ~off_guide & alive[members]
            pos[members[ok]] = ref_pos[ok] + disp[ok]
            zncc[members[ok]] = res.zncc[ok]
            prev_params[members] = np.where(ok[:, None], res.params, 0.0)
        found = np.all(np.isfinite(pos), axis=1)
        mode[~found] = LOST
        velocity = np.where(found[:, None], pos - last, 0.0)
        last = pos
        if reference == "previous":
            ref_img = img
        out.append(PTVFrame(pos, mode, zncc))
    return out
