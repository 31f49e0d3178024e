"""Marker-dot plates (the VIC-3D / DICe target): dots, three hollow markers, grid labels.

A view usually shows only part of the plate. Dots are found as blobs of either
polarity after dividing out the lighting (a heavily smoothed copy of the image),
so a gradient or vignetting does not move the threshold. Each dot's centre is its
contrast-weighted centroid over a slightly grown mask (all of the blurred edge
counts, so blur does not shift it); the perspective bias of a disc's centroid is
removed later, when the calibration knows the pose. The three markers are the
blobs with a hole. The lattice is grown outwards from a marker, re-estimating the
local grid vectors at every dot, and only the dots whose labels are coherent with
their image neighbours' and joined to the marker through them keep their labels
(a patch labelled whole steps off is dropped, see :mod:`pcstrain.imaging.grid`);
the markers then fix the grid steps (i, j) of every dot from the origin marker, and
a dot whose place disagrees with its labelled neighbours along a grid line is
dropped as ambiguous.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np
from scipy.spatial import cKDTree

from pcstrain.imaging.grid import label_grid

#: Blobs smaller than this (px) are noise, not dots.
MIN_DOT_AREA = 12.0
#: A blob is a marker when its hole covers at least this fraction of its filled area.
MIN_HOLE_FRACTION = 0.06
#: A dot is kept when its filled area is within this factor of the median of its nearest blobs'.
AREA_TOLERANCE = 3.0
#: Blobs whose areas make a dot's local median: dot size changes slowly across the plate, but a
#: wide lens and an oblique view change it many times over across the image.
AREA_NEIGHBOURS = 9
#: A labelled dot further than this fraction of the local pitch from where its
#: neighbours' homography puts it is ambiguous and dropped.
LABEL_TOLERANCE = 0.2
#: Fewest labelled dots a view must give.
MIN_DOTS = 12
#: Hollow marker dots on a plate.
MARKERS = 3


@dataclass
class DotBlobs:
    """Dots found in one image: centres (N, 2) px, ink areas (N,) px, and which are markers."""

    centres: np.ndarray
    areas: np.ndarray
    is_marker: np.ndarray


@dataclass
class PlateDetection:
    """Labelled dots of one view: grid steps (N, 2) from the origin marker, centres (N, 2), ink areas (N,)."""

    ij: np.ndarray
    centres: np.ndarray
    areas: np.ndarray
    n_blobs: int

    @property
    def dropped(self) -> int:
        """Dots found (markers aside) but left unlabelled: incoherent with their neighbours, or ambiguous."""
        return self.n_blobs - MARKERS - len(self.ij)


class PlateNotFound(Exception):
    """The plate could not be labelled in a view; the message says what was found."""


def _lighting(image: np.ndarray) -> np.ndarray:
    """A smooth estimate of the local mean grey level (many dot pitches wide)."""
    h, w = image.shape
    scale = max(1, int(round(max(h, w) / 256)))
    sw, sh = max(1, w // scale), max(1, h // scale)
    # Cropped to whole blocks, the area average takes OpenCV's fast integer-ratio path.
    small = cv2.resize(image[:sh * scale, :sw * scale], (sw, sh), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), max(small.shape) / 24)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _blobs_of(img: np.ndarray, sign: float, binary: np.ndarray) -> DotBlobs:
    """Dot-like blobs of one polarity (``sign`` 1: dark dots, -1: bright dots) with mask ``binary``."""
    h, w = binary.shape
    n, labels, stats, cents = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 1:
        return DotBlobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool))
    # Holes: contours inside a blob (two-level hierarchy), attributed to the blob they lie in.
    contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    hole_area = np.zeros(n)
    if hier is not None:
        for c, hinfo in zip(contours, hier[0]):
            if hinfo[3] >= 0:  # a hole; its contour pixels belong to the enclosing blob
                x, y = c[0, 0]
                hole_area[labels[y, x]] += cv2.contourArea(c)
    x, y, bw, bh, area = stats[1:].T
    filled = area + hole_area[1:]
    pad = 3
    ok = ((area >= MIN_DOT_AREA) & (np.maximum(bw, bh) <= 6 * np.minimum(bw, bh))
          & (filled >= 0.35 * bw * bh) & (x >= pad + 2) & (y >= pad + 2)
          & (x + bw <= w - pad - 2) & (y + bh <= h - pad - 2) & (filled < binary.size / 50))
    if ok.sum() == 0:
        return DotBlobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool))
    ok &= _near_median_area(cents[1:], filled, ok)
    keep = np.flatnonzero(ok) + 1
    # 16-bit labels dilate ~2x faster than float32 (which holds labels exactly up to 2^24).
    lut = np.zeros(n, np.uint16 if len(keep) < 1 << 16 else np.float32)
    lut[keep] = np.arange(1, len(keep) + 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * pad + 1, 2 * pad + 1))
    # Dilating the label image grows each dot's mask by pad (where two meet, the higher label
    # wins); the 2-px ring around the grown masks is the paper next to each dot.
    grown = cv2.dilate(np.take(lut, labels), kernel)
    ring = cv2.dilate(grown, np.ones((5, 5), np.uint8))
    cx, cy, mass, core, spread = _dot_sums(np.ascontiguousarray(img, np.float32), grown, ring,
                                           np.ascontiguousarray(stats[keep, :4]), pad, sign)
    # Ink area: the contrast mass over the full contrast (independent of blur and threshold).
    with np.errstate(invalid="ignore", divide="ignore"):
        ink_area = mass / core
    is_marker = hole_area[keep] >= MIN_HOLE_FRACTION * filled[keep - 1]
    # A dot whose surroundings are not uniform paper (the plate's edge, a neighbour, glare) is off.
    good = np.isfinite(cx) & np.isfinite(cy) & (mass > 0) & (spread < 0.1 * core)
    return DotBlobs(np.column_stack([cx, cy])[good], ink_area[good], is_marker[good])


def _near_median_area(centres: np.ndarray, filled: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Which blobs have a filled area within :data:`AREA_TOLERANCE` of the median of their nearest
    :data:`AREA_NEIGHBOURS` candidate blobs (themselves included)."""
    keep = np.zeros(len(filled), bool)
    idx = np.flatnonzero(ok)
    _, nn = cKDTree(centres[idx]).query(centres[idx], k=min(AREA_NEIGHBOURS, len(idx)))
    med = np.median(filled[idx][np.reshape(nn, (len(idx), -1))], axis=1)
    keep[idx] = (filled[idx] > med / AREA_TOLERANCE) & (filled[idx] < med * AREA_TOLERANCE)
    return keep


# Serial and GIL-free: views are detected in parallel threads (boards._detect_all).
@numba.njit(nogil=True, cache=True, error_model="numpy")
def _dot_sums(img, grown, ring, boxes, pad, sign):
    """Per dot (label k + 1, box ``boxes[k]`` = x, y, w, h): its contrast-weighted centroid, contrast
    mass, peak contrast and the scatter of its ring about the ring's plane, all relative to that plane.

    The paper in the ring is fitted by a plane in x, y about the box centre (lighting gradients,
    vignetting), so the contrast ``sign * (1 - grey / paper)`` is relative to the local paper and
    the lighting does not weight the centroid.
    """
    n = boxes.shape[0]
    h, w = img.shape
    cx = np.empty(n)
    cy = np.empty(n)
    mass = np.empty(n)
    core = np.empty(n)
    spread = np.empty(n)
    for k in range(n):
        lab = k + 1
        x0 = boxes[k, 0] + boxes[k, 2] / 2
        y0 = boxes[k, 1] + boxes[k, 3] / 2
        xa, ya = max(boxes[k, 0] - pad - 2, 0), max(boxes[k, 1] - pad - 2, 0)
        xb, yb = min(boxes[k, 0] + boxes[k, 2] + pad + 2, w), min(boxes[k, 1] + boxes[k, 3] + pad + 2, h)
        s1 = sx = sy = sxx = sxy = syy = sv = svx = svy = 0.0
        for yy in range(ya, yb):
            for xx in range(xa, xb):
                if grown[yy, xx] == 0 and ring[yy, xx] == lab:
                    rx, ry, v = xx - x0, yy - y0, np.float64(img[yy, xx])
                    s1 += 1.0
                    sx += rx
                    sy += ry
                    sxx += rx * rx
                    sxy += rx * ry
                    syy += ry * ry
                    sv += v
                    svx += v * rx
                    svy += v * ry
        M = np.array(((s1, sx, sy), (sx, sxx, sxy), (sy, sxy, syy))) + 1e-9 * np.eye(3)
        plane = np.linalg.solve(M, np.array((sv, svx, svy)))
        cnt = max(s1, 1.0)
        s2 = 0.0
        for yy in range(ya, yb):
            for xx in range(xa, xb):
                if grown[yy, xx] == 0 and ring[yy, xx] == lab:
                    fit = plane[0] + plane[1] * (xx - x0) + plane[2] * (yy - y0)
                    s2 += ((img[yy, xx] - fit) / max(abs(fit), 1e-9)) ** 2
        spread[k] = np.sqrt(s2 / cnt)
        sm = sx = sy = top = 0.0
        for yy in range(ya, yb):
            for xx in range(xa, xb):
                if grown[yy, xx] == lab:
                    paper = plane[0] + plane[1] * (xx - x0) + plane[2] * (yy - y0)
                    rel = sign * (1.0 - img[yy, xx] / paper)
                    sm += rel
                    sx += rel * xx
                    sy += rel * yy
                    top = max(top, rel)
        mass[k] = sm
        core[k] = top
        cx[k] = sx / sm
        cy[k] = sy / sm
    return cx, cy, mass, core, spread


def find_dots(image: np.ndarray) -> DotBlobs:
    """Dots of a marker-dot plate in a grey image, black on white or white on black.

    The polarity is the one whose blobs are more numerous (the paper of the other
    polarity is one connected region, never a dot).
    """
    img = np.asarray(image, np.float32)
    light = np.maximum(_lighting(img), 1e-3)
    best = DotBlobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool))
    # The dots of each polarity: 15 % darker or brighter than the local mean.
    for sign, binary in ((1.0, cv2.compare(img, light * np.float32(0.85), cv2.CMP_LT)),
                         (-1.0, cv2.compare(img, light * np.float32(1.15), cv2.CMP_GT))):
        blobs = _blobs_of(img, sign, binary)
        if len(blobs.areas) > len(best.areas):
            best = blobs
    return best


_SYMMETRIES = [np.array(m) for m in (((1, 0), (0, 1)), ((-1, 0), (0, -1)), ((0, -1), (1, 0)), ((0, 1), (-1, 0)),
                                     ((1, 0), (0, -1)), ((-1, 0), (0, 1)), ((0, 1), (1, 0)), ((0, -1), (-1, 0)))]


def _orient(rel_markers: np.ndarray, nx: int, ny: int) -> tuple[int, np.ndarray] | None:
    """Which marker is the origin and the lattice map S with S (rel - rel_origin) = (i, j).

    Candidates put one marker (nx, 0) and another (0, ny) from the origin. Seen
    from the front (board z away from the camera) S is a rotation; a mirror S is a
    view of the back of a double-sided plate, allowed only when it is not a
    second answer (nx == ny).
    """
    found = []
    for o in range(3):
        others = [k for k in range(3) if k != o]
        for S in _SYMMETRIES:
            d = (rel_markers[others] - rel_markers[o]) @ S.T
            if {tuple(d[0]), tuple(d[1])} == {(nx, 0), (0, ny)}:
                found.append((o, S))
    if not found:
        return None
    proper = [f for f in found if np.linalg.det(f[1]) > 0]
    if len(found) == 1:
        return found[0]
    return proper[0] if len(proper) == 1 else None


def _consistent(ij: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Dots whose place agrees with their labelled neighbours along both grid axes.

    Along a grid line the dots are locally evenly spaced (perspective and lens
    distortion change the spacing slowly), so a dot is checked against the midpoint
    of its two neighbours, or where its two nearer neighbours on one side put it.
    A dot with no such pair along either axis cannot be checked and is dropped.
    """
    lo = ij.min(axis=0) - 2
    shape = tuple(ij.max(axis=0) - lo + 3)
    grid = np.full(shape + (2,), np.nan)
    gi, gj = (ij - lo).T
    grid[gi, gj] = uv
    ok = np.ones(len(ij), bool)
    checked = np.zeros(len(ij), bool)
    for di, dj in ((1, 0), (0, 1)):
        def at(k):
            return grid[gi + k * di, gj + k * dj]
        # The mean step to the neighbours there are; NaN with neither, and the dot stays unchecked
        # (no warnings filter: views are detected in parallel threads and filters are process-wide).
        ahead, behind = np.linalg.norm(at(1) - uv, axis=1), np.linalg.norm(uv - at(-1), axis=1)
        pitch = np.where(np.isnan(ahead), behind, np.where(np.isnan(behind), ahead, (ahead + behind) / 2))
        guesses = ((at(1) + at(-1)) / 2, 2 * at(1) - at(2), 2 * at(-1) - at(-2))
        for g in guesses:
            err = np.linalg.norm(g - uv, axis=1)
            have = np.isfinite(err)
            ok[have] &= err[have] <= LABEL_TOLERANCE * pitch[have]
            checked |= have
    return ok & checked


def detect_plate(image: np.ndarray, nx: int, ny: int) -> PlateDetection:
    """Find and label a marker-dot plate's dots in one grey image.

    Parameters
    ----------
    image : (H, W) array
        Grey image, any numeric type.
    nx, ny : int
        Grid steps from the origin marker to the +x and the +y marker.

    Returns
    -------
    PlateDetection
        The labelled dots (markers excluded: a ring's centroid is not its dot's).

    Raises
    ------
    PlateNotFound
        With what was found, e.g. "62 dots, 2 of 3 markers".
    """
    blobs = find_dots(image)
    n, m = len(blobs.areas), int(blobs.is_marker.sum())
    found = f"found {n} dots, " + (f"{m} of {MARKERS} markers" if m <= MARKERS
                                   else f"{m} hollow dots where {MARKERS} markers belong")
    if n < MIN_DOTS or m != MARKERS:
        raise PlateNotFound(found)
    markers = np.flatnonzero(blobs.is_marker)
    # Grown from each marker in turn: where the growth from one goes astray (and its labels are cut
    # off as incoherent), the growth from another may reach all three; the most dots labelled win.
    best, why = None, ""
    for seed in markers:
        rel, reached = label_grid(blobs.centres, int(seed))
        if not reached[markers].all():
            why = why or f"{found}, but the markers are not on one coherently labelled grid"
            continue
        orient = _orient(rel[markers], nx, ny)
        if orient is None:
            why = why or f"{found}, but they are not {nx} and {ny} grid steps from a common origin"
            continue
        o, S = orient
        use = reached & ~blobs.is_marker
        ij, uv, areas = ((rel - rel[markers[o]]) @ S.T)[use], blobs.centres[use], blobs.areas[use]
        ok = _consistent(ij, uv)
        if best is None or ok.sum() > len(best.ij):
            best = PlateDetection(ij[ok], uv[ok], areas[ok], n)
            if len(best.ij) == n - MARKERS:
                break  # every dot labelled: no other growth can label more
    if best is None:
        raise PlateNotFound(why)
    if len(best.ij) < MIN_DOTS:
        raise PlateNotFound(f"{found}, only {len(best.ij)} dots labelled consistently")
    return best
