"""One 2-D DIC run: a prepared reference matched against current images.

Prepare once (reference intensities, gradients, the grid of subsets), match many:
seeds by normalised cross-correlation search, IC-GN from there, then
reliability-guided propagation: the unsolved neighbours of solved points are solved
in waves, each taking as its starting guess the shape function of its
best-correlated solved neighbour. Points whose correlation or convergence fails are
invalid and seed nothing.

Only the part of each image the subsets need is converted, filtered and prefiltered:
the reference around the grid, the current image around where the subsets are found
(grown when they move further), each with an apron wide enough that the recursive
B-spline prefilter gives the same coefficients as on the whole image. Thresholds on
intensities are fractions of the reference's own grey-level range, so 8-bit, 16-bit,
float and colour images of one scene give the same result.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from pcstrain.dic.adaptive import grow_failed
from pcstrain.dic.icgn import (MIN_TEXTURE, NOT_REACHED, OK, OUT_OF_IMAGE, STATUS_TEXT, basis, icgn, n_params, propagate,
                               quadratic_projector, subset_factors, subset_std)
from pcstrain.dic.interpolation import MARGIN, BSplineImage
from pcstrain.dic.preprocess import local_contrast, prefilter
from pcstrain.dic.roi import Grid, roi_mask, subset_grid
from pcstrain.dic.uncertainty import match_covariance, noise_correlation, translation_inverse
from pcstrain.errors import InputError

log = logging.getLogger(__name__)


class NoSeedError(InputError):
    """No subset of the reference correlates anywhere in the current image."""


@dataclass(frozen=True)
class DICSettings:
    """Correlation settings.

    Parameters
    ----------
    subset : int
        Subset size, px (odd).
    step : int
        Grid step, px.
    order : int
        Shape function order: 1 (affine) or 2 (quadratic).
    interpolation : int
        B-spline order of the image interpolation: 3 or 5.
    max_iterations : int
        IC-GN iterations per subset.
    tolerance : float
        Convergence when the warp's update moves the subset by less than this (px, at its
        edge). IC-GN converges linearly at about 1 % per iteration, so the default leaves a
        subset within ~1e-4 px of full convergence (measured on speckle under shift, 8 %
        stretch and 2 deg rotation: RMS 1e-5 px, at most 6e-5 px for first order, 1.5e-4 px
        for second), in about one iteration from a neighbour's warp.
    zncc_min : float
        A point with lower ZNCC is invalid and does not propagate.
    prefilter_sigma : float
        Gaussian low-pass of both images before interpolation, px (0: none). The
        interpolant's systematic sub-pixel error (periodic in the displacement's fraction
        of a pixel) becomes a relative strain error wherever a field spans less than a few
        pixels of displacement (+1.4 % on nu at 0.1 % axial strain through the ray-traced
        cell); 0.8 px cuts it about 5 times but costs precision on finer or noisier
        patterns, so 2-D DIC leaves it to the caller and the stereo reconstruction tracks
        each camera with at least :data:`pcstrain.stereo.reconstruct.TRACK_PREFILTER`.
    contrast_window : int, optional
        Local contrast rescaling over windows of this many px.
    search : int, optional
        Seed search radius, px (None: the whole image).
    seeds : int
        Candidate seeds to try per connected region before giving up.

    Raises
    ------
    InputError
        On an ``order`` or ``interpolation`` not offered.
    """

    subset: int = 31
    step: int = 10
    order: int = 1
    interpolation: int = 5
    max_iterations: int = 40
    tolerance: float = 0.01
    zncc_min: float = 0.9
    prefilter_sigma: float = 0.0
    contrast_window: int | None = None
    search: int | None = None
    seeds: int = 5
    #: Failed subsets grow by 4 px and are retried up to this size (None: no retry; :mod:`pcstrain.dic.adaptive`).
    subset_max: int | None = None

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise InputError(f"`order` {self.order}: choose 1 or 2")
        if self.interpolation not in MARGIN:
            raise InputError(f"interpolation {self.interpolation}: choose 3 (cubic) or 5 (quintic)")
        if not -1 <= self.zncc_min < 1:
            raise InputError(f"zncc_min {self.zncc_min} must be in [-1, 1)")
        if self.subset_max is not None and self.subset_max < self.subset:
            raise InputError(f"`subset_max` {self.subset_max} is smaller than `subset` {self.subset}")

    @property
    def half(self) -> int:
        return self.subset // 2


@dataclass
class DICResult:
    """Per point: subset centre, shape parameters, ZNCC, validity and solver status."""

    centres: np.ndarray
    params: np.ndarray
    zncc: np.ndarray
    valid: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    order: int
    grid: Grid
    #: (n, 2, 2) covariance of (u, v) per point, px^2, from its residual and Hessian (NaN where invalid).
    covariance: np.ndarray | None = None
    #: (n,) subset size each point was last matched with, px (with adaptive subsets; else None).
    subset: np.ndarray | None = None

    def _col(self, k: int) -> np.ndarray:
        return np.where(self.valid, self.params[:, k], np.nan)

    @property
    def u(self) -> np.ndarray:
        return self._col(0)

    @property
    def v(self) -> np.ndarray:
        return self._col(3 if self.order == 1 else 6)

    @property
    def sigma(self) -> np.ndarray:
        """(n, 2) standard deviations of u and v, px (NaN where unknown)."""
        if self.covariance is None:
            return np.full((len(self.valid), 2), np.nan)
        return np.sqrt(np.diagonal(self.covariance, axis1=1, axis2=2))

    @property
    def exx(self) -> np.ndarray:
        return self._col(1)

    @property
    def eyy(self) -> np.ndarray:
        return self._col(5 if self.order == 1 else 8)

    @property
    def exy(self) -> np.ndarray:
        uy = self._col(2)
        vx = self._col(4 if self.order == 1 else 7)
        return 0.5 * (uy + vx)

    def summary(self) -> str:
        counts = {STATUS_TEXT[s]: int(np.sum(self.status == s)) for s in np.unique(self.status)}
        return f"{int(self.valid.sum())}/{len(self.valid)} points valid ({', '.join(f'{k}: {v}' for k, v in counts.items())})"


#: Pixels a cut edge of a crop is kept from the samples: the quintic prefilter's slower pole
#: (0.43) decays below 1e-13 over this distance, so coefficients there equal the whole image's.
APRON = 36
#: Pixels the current image's crop extends beyond where the subsets are expected.
ALLOWANCE = 32
#: Taps of each interpolation order before (and, plus one, after) a sample's pixel.
_TAP = {3: 1, 5: 2}


def _grey(image: np.ndarray) -> np.ndarray:
    """The image as given (any dtype, not copied), checked to be grey or colour (H, W, 3|4)."""
    a = np.asarray(image)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise InputError(f"expected a grey or colour image, got an array of shape {a.shape}")
    if a.ndim == 2 and not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise InputError(f"expected a numeric image, got dtype {a.dtype}")
    return a


def _filter_reach(settings: "DICSettings") -> int:
    """Pixels beyond a region that its preprocessing filters read."""
    reach = 2 * settings.contrast_window if settings.contrast_window else 0
    return reach + (int(np.ceil(4 * settings.prefilter_sigma)) + 1 if settings.prefilter_sigma > 0 else 0)


def _region(raw: np.ndarray, box: tuple[int, int, int, int], settings: "DICSettings") -> np.ndarray:
    """Grey float64 of ``raw[y0:y1, x0:x1]`` preprocessed as ``settings`` ask; the filters read
    around the box as they would on the whole image."""
    x0, y0, x1, y1 = box
    r = _filter_reach(settings)
    H, W = raw.shape[:2]
    X0, Y0, X1, Y1 = max(x0 - r, 0), max(y0 - r, 0), min(x1 + r, W), min(y1 + r, H)
    sub = raw[Y0:Y1, X0:X1]
    if sub.ndim == 3:  # OpenCV's luminance weights, channels in OpenCV's BGR order
        img = sub[..., 0] * 0.114 + sub[..., 1] * 0.587 + sub[..., 2] * 0.299
    else:
        img = sub.astype(np.float64)
    if settings.contrast_window:
        img = local_contrast(img, settings.contrast_window) * 255.0
    img = prefilter(img, settings.prefilter_sigma)
    return np.ascontiguousarray(img[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0], dtype=np.float64)


def _clip_box(box, shape) -> tuple[int, int, int, int]:
    H, W = shape
    x0, y0, x1, y1 = box
    return max(int(x0), 0), max(int(y0), 0), min(int(x1), W), min(int(y1), H)


def _window(box, shape, interp: int) -> np.ndarray:
    """Sample pixels (crop coordinates, inclusive) whose taps all hold the whole image's coefficients."""
    H, W = shape
    x0, y0, x1, y1 = box
    t = _TAP[interp]
    lo_x = t if x0 == 0 else APRON
    lo_y = t if y0 == 0 else APRON
    hi_x = (x1 - x0 - 2 - t) if x1 == W else (x1 - x0 - 1 - APRON)
    hi_y = (y1 - y0 - 2 - t) if y1 == H else (y1 - y0 - 1 - APRON)
    return np.array([lo_x, lo_y, hi_x, hi_y], np.int64)


def _intensity_scale(img: np.ndarray) -> float:
    """The grey-level range of an image (robust to a few hot or dead pixels)."""
    step = max(1, int(np.sqrt(img.size / 250_000)))
    lo, hi = np.percentile(img[::step, ::step], [0.1, 99.9])
    return float(hi - lo) if hi > lo else float(np.ptp(img))


@dataclass
class Reference:
    """A reference image prepared for matching: intensities, gradients, grid of subsets.

    Prepare once with :meth:`prepare`, then :meth:`match` any number of current images.

    Attributes
    ----------
    image, gx, gy : ndarray
        Intensities and gradients of the part of the image the subsets need, its pixel
        [0, 0] at image position ``origin`` (x, y).
    grid : Grid
        The subsets' centres.
    settings : DICSettings
    texture : ndarray
        Each subset's intensity spread (too little cannot be matched).
    shape : (int, int)
        The whole image's (H, W).
    """

    image: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    grid: Grid
    settings: DICSettings
    texture: np.ndarray = field(repr=False)
    origin: tuple[int, int] = (0, 0)
    shape: tuple[int, int] = (0, 0)
    #: Grey-level range of the reference: every intensity threshold is a fraction of it.
    scale: float = 255.0
    #: Hessian factors per shape-function order, computed on first use and kept for every match.
    _factors: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def prepare(cls, image: np.ndarray, settings: DICSettings = DICSettings(), roi: np.ndarray | None = None,
                grid: Grid | None = None) -> "Reference":
        """``roi``: boolean mask for a new grid; ``grid``: explicit subset centres with their
        grid topology (e.g. material points carried over from an earlier reference).

        ``image``: grey (H, W) or colour (H, W, 3|4) in any numeric type and range.
        """
        raw = _grey(image)
        shape = raw.shape[:2]
        if grid is None:
            mask = np.ones(shape, bool) if roi is None else roi
            grid = subset_grid(mask, settings.subset, settings.step, MARGIN[settings.interpolation] + 1)
        c = grid.centres
        # Gradients at the subsets' pixels need coefficients 2 px further, clean of the cut's apron.
        reach = max(settings.subset, settings.subset_max or 0) // 2 + 2 + APRON
        box = _clip_box((c[:, 0].min() - reach, c[:, 1].min() - reach, c[:, 0].max() + reach + 1,
                         c[:, 1].max() + reach + 1), shape) if len(c) else (0, 0, min(shape[1], 8), min(shape[0], 8))
        img = _region(raw, box, settings)
        gx, gy = BSplineImage.from_image(img, settings.interpolation).gradients_at_pixels()
        # Subset standard deviation: the texture that seeds are chosen by.
        texture = np.empty(len(c))
        subset_std(img, np.array(box[:2], np.int64), np.ascontiguousarray(c), settings.half, texture)
        return cls(img, gx, gy, grid, settings, texture, (box[0], box[1]), shape, _intensity_scale(img))

    def hessian_factors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cholesky factors (n, p, p) of the subsets' Gauss-Newton Hessians, their ok flags and the
        subsets' reference sums (n, 2 + 2 p) (see :func:`pcstrain.dic.icgn.subset_factors`)."""
        order = self.settings.order
        if order not in self._factors:
            n, npar = len(self.grid.centres), n_params(order)
            L = np.empty((n, npar, npar))
            ok = np.empty(n, np.bool_)
            sums = np.empty((n, 2 + 2 * npar))
            subset_factors(self.image, self.gx, self.gy, np.array(self.origin, np.int64),
                           np.ascontiguousarray(self.grid.centres), self.settings.half, basis(order), L, ok, sums)
            self._factors[order] = (L, ok, sums)
        return self._factors[order]

    def translation_inverse(self) -> np.ndarray:
        """The translation blocks (n, 2, 2) of the subsets' inverse Hessians for this order
        (:func:`pcstrain.dic.uncertainty.translation_inverse`), computed once."""
        key = ("translation", self.settings.order)
        if key not in self._factors:
            L, ok, _ = self.hessian_factors()
            self._factors[key] = translation_inverse(L, ok, self.settings.order)
        return self._factors[key]

    def noise_inflation(self) -> np.ndarray:
        """Each subset's match variance inflation (n,) from the prefilter's correlated noise
        (:func:`pcstrain.dic.uncertainty.noise_correlation`; 1 without a prefilter), computed once."""
        if "noise" not in self._factors:
            self._factors["noise"] = noise_correlation(self.gx, self.gy, self.origin, self.grid.centres,
                                                       self.settings.half, self.settings.prefilter_sigma)
        return self._factors["noise"]

    def with_order(self, order: int) -> "Reference":
        """The same prepared reference matched with another shape-function order."""
        return self if order == self.settings.order else replace(self, settings=replace(self.settings, order=order))

    def match(self, current: np.ndarray, guess: np.ndarray | None = None, seeds: np.ndarray | None = None,
              initial: tuple[np.ndarray, np.ndarray] | None = None, lost_ok: bool = False) -> DICResult:
        """Correlate ``current`` against this reference.

        ``guess`` (n, n_params) starts every point there (e.g. the previous frame's
        result) and propagation only fills the points that fail; regions still
        unsolved are seeded by search (``seeds``: indices of points to try first) and
        the field propagated from there. ``initial`` = (indices, params) gives a few
        points known starting guesses (e.g. from feature matches) to seed from instead.
        Where nothing correlates, :class:`NoSeedError` is raised, or with ``lost_ok``
        every point is returned invalid (a frame of a series that lost the pattern).
        """
        s = self.settings
        raw = _grey(current)
        if raw.shape[:2] != self.shape:
            raise InputError(f"current image is {raw.shape[1]}x{raw.shape[0]}, the reference is "
                             f"{self.shape[1]}x{self.shape[0]}")
        n = len(self.grid.centres)
        npar = n_params(s.order)
        state = _State(n, npar)
        if n == 0:
            return DICResult(self.grid.centres.copy(), state.params, state.zncc, state.tried, state.status, state.iters,
                             s.order, self.grid)
        solver = _Solver(self, _Current(raw, s, self.shape))
        if guess is not None:
            guess = np.asarray(guess, float)
            if guess.shape != (n, npar):
                raise InputError(f"initial guess must have shape ({n}, {npar}), got {guess.shape}")
            solver.solve(np.arange(n), guess, state)
            # Points the guess did not bring home get another try from solved neighbours.
            state.tried &= state.good(s.zncc_min)
            solver.propagate(state)
        if initial is not None:
            idx, params = initial
            if len(idx):
                solver.solve(np.asarray(idx, np.int64), np.asarray(params, float), state)
                solver.propagate(state)
        # Every connected part of the grid that nothing has reached gets its own seed.
        labels = self._components()
        regions = np.unique(labels)
        for comp in regions:
            members = np.flatnonzero(labels == comp)
            if state.good(s.zncc_min)[members].any():
                continue
            if seeds is not None:
                members = np.intersect1d(np.asarray(seeds, int), members) if np.isin(seeds, members).any() else members
            try:
                self._seed(solver, state, members)
            except NoSeedError:
                if len(regions) == 1 and guess is None and initial is None and not lost_ok:
                    raise
                log.warning("a region of %d points found no seed; its points are invalid", len(members))
                continue
            solver.propagate(state)
        valid = state.tried & (state.status == OK) & (state.zncc >= s.zncc_min)
        cov = match_covariance(self.texture, state.zncc, self.translation_inverse(), state.params, valid, s.half, s.order,
                               self.noise_inflation())
        result = DICResult(self.grid.centres.copy(), state.params, state.zncc, valid, state.status, state.iters,
                           s.order, self.grid, cov)
        return grow_failed(self, raw, result) if s.subset_max else result

    def _components(self) -> np.ndarray:
        """Connected part (4-neighbours) of the grid each point belongs to."""
        imap, rows, cols = self.grid.index_map()  # over the points' bounding box: a small ROI stays small
        if len(rows) == 0:
            return np.zeros(0, np.int32)
        _, lab = cv2.connectedComponents((imap >= 0).astype(np.uint8), connectivity=4)
        return lab[rows, cols]

    def _seed(self, solver: "_Solver", state: "_State", members: np.ndarray) -> None:
        """Search the best-textured points of ``members`` in the current image until one correlates."""
        s = self.settings
        candidates = members[np.argsort(-self.texture[members])]
        tried = []
        for k in candidates[: s.seeds]:
            if self.texture[k] <= 0:
                break
            cx, cy = self.grid.centres[k]
            dx, dy, best = self._search(solver.current, int(cx), int(cy))
            p0 = np.zeros((1, n_params(s.order)))
            p0[0, 0] = dx
            p0[0, 3 if s.order == 1 else 6] = dy
            solver.solve(np.array([k]), p0, state)
            tried.append((int(cx), int(cy), float(state.zncc[k]) if np.isfinite(state.zncc[k]) else float(best)))
            if state.status[k] == OK and state.zncc[k] >= s.zncc_min:
                state.seeds.append(int(k))
                return
        where = "; ".join(f"({x},{y}) ZNCC {z:.2f}" for x, y, z in tried[:3]) or "no textured subset"
        raise NoSeedError(f"no seed found: tried {len(tried)} subsets ({where}); need ZNCC >= {s.zncc_min}")

    def _search(self, cur: "_Current", cx: int, cy: int) -> tuple[float, float, float]:
        """Integer displacement of the subset at (cx, cy) by normalised cross-correlation.

        Nearby first (most motions are small); if nothing there correlates, over the
        whole search area on a 2x reduced image, refined at full resolution.
        """
        s = self.settings
        h = s.half
        H, W = self.shape
        ox, oy = self.origin
        tpl = self.image[cy - h - oy:cy + h + 1 - oy, cx - h - ox:cx + h + 1 - ox].astype(np.float32)

        def match(x0, y0, x1, y1, level=1):
            x0, y0, x1, y1 = _clip_box((x0, y0, x1, y1), (H, W))
            if x1 - x0 < s.subset or y1 - y0 < s.subset:
                return 0, 0, -1.0
            win = cur.region((x0, y0, x1, y1)).astype(np.float32)
            t = tpl
            if level > 1:
                win = cv2.resize(win, None, fx=1 / level, fy=1 / level, interpolation=cv2.INTER_AREA)
                t = cv2.resize(tpl, None, fx=1 / level, fy=1 / level, interpolation=cv2.INTER_AREA)
            score = cv2.matchTemplate(win, t, cv2.TM_CCOEFF_NORMED)
            _, best, _, (i, j) = cv2.minMaxLoc(score)
            return x0 + i * level, y0 + j * level, float(best)

        reach = s.subset if s.search is None else min(s.search, s.subset)
        x, y, best = match(cx - h - reach, cy - h - reach, cx + h + reach + 1, cy + h + reach + 1)
        if best < 0.7 and (s.search is None or s.search > reach):
            r = s.search
            area = (0, 0, W, H) if r is None else (cx - h - r, cy - h - r, cx + h + r + 1, cy + h + r + 1)
            x, y, _ = match(*area, level=2)
            x, y, best = match(x - 3, y - 3, x + s.subset + 3, y + s.subset + 3)
        return float(x + h - cx), float(y + h - cy), best


class _State:
    def __init__(self, n: int, npar: int) -> None:
        self.params = np.full((n, npar), np.nan)
        self.zncc = np.full(n, np.nan)
        self.status = np.full(n, NOT_REACHED, np.int64)
        self.iters = np.zeros(n, np.int64)
        self.tried = np.zeros(n, bool)
        self.seeds: list[int] = []

    def good(self, zmin: float) -> np.ndarray:
        return self.tried & (self.status == OK) & (self.zncc >= zmin)


class _Current:
    """The current image's B-spline coefficients over the part the subsets reach, grown on demand."""

    def __init__(self, raw: np.ndarray, settings: DICSettings, shape: tuple[int, int]) -> None:
        self.raw = raw
        self.settings = settings
        self.shape = shape
        self.box: tuple[int, int, int, int] | None = None
        self.coef = np.zeros((0, 0))
        self.window = np.zeros(4, np.int64)

    @property
    def origin(self) -> np.ndarray:
        return np.array(self.box[:2], np.int64)

    @property
    def whole(self) -> bool:
        return self.box == (0, 0, self.shape[1], self.shape[0])

    def region(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """Preprocessed grey levels of a box (for the seed search)."""
        return _region(self.raw, box, self.settings)

    def cover(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Make the coefficients hold every sample position in [x0, x1] x [y0, y1] (image px)."""
        pad = ALLOWANCE + APRON + _TAP[self.settings.interpolation] + 1
        want = _clip_box((np.floor(x0) - pad, np.floor(y0) - pad, np.ceil(x1) + pad + 1, np.ceil(y1) + pad + 1),
                         self.shape)
        if self.box is not None:
            b = self.box
            inner = (b[0] + (APRON if b[0] else 0), b[1] + (APRON if b[1] else 0),
                     b[2] - (APRON if b[2] < self.shape[1] else 0), b[3] - (APRON if b[3] < self.shape[0] else 0))
            # Within the image: where the coefficients reach its edge there is nothing more to cover.
            need = (max(x0 - 3, 0), max(y0 - 3, 0), min(x1 + 4, self.shape[1]), min(y1 + 4, self.shape[0]))
            if inner[0] <= need[0] and inner[1] <= need[1] and inner[2] >= need[2] and inner[3] >= need[3]:
                return
            want = (min(want[0], b[0]), min(want[1], b[1]), max(want[2], b[2]), max(want[3], b[3]))
        self.box = want
        interp = self.settings.interpolation
        self.coef = BSplineImage.from_image(_region(self.raw, want, self.settings), interp).coef
        self.window = _window(want, self.shape, interp)

    def cover_whole(self) -> None:
        self.cover(0, 0, self.shape[1] - 1, self.shape[0] - 1)


class _Solver:
    def __init__(self, ref: Reference, current: _Current) -> None:
        self.ref = ref
        self.current = current
        self.projector = quadratic_projector(ref.settings.half)
        self.chol, self.chol_ok, self.sums = ref.hessian_factors()
        self.imap, self.rows, self.cols = ref.grid.index_map()
        self.centres = np.ascontiguousarray(ref.grid.centres)
        self.min_std = MIN_TEXTURE * ref.scale

    def _extent(self, idx: np.ndarray, params: np.ndarray) -> np.ndarray:
        """(k, 4) x0, y0, x1, y1 (image px) of the warped subsets of points ``idx``; NaN where unknown."""
        s = self.ref.settings
        h = s.half
        t = np.arange(-h, h + 1, dtype=float)
        e = np.full_like(t, float(h))
        # The warped subset's outline: the extremes of an affine or quadratic warp on a square lie there.
        dx = np.concatenate([t, t, -e, e])
        dy = np.concatenate([-e, e, t, t])
        if s.order == 1:
            B = np.stack([np.ones_like(dx), dx, dy])
        else:
            B = np.stack([np.ones_like(dx), dx, dy, 0.5 * dx * dx, dx * dy, 0.5 * dy * dy])
        nb = B.shape[0]
        x = self.centres[idx, :1] + dx + params[:, :nb] @ B
        y = self.centres[idx, 1:] + dy + params[:, nb:] @ B
        return np.column_stack([x.min(axis=1), y.min(axis=1), x.max(axis=1), y.max(axis=1)])

    def _cover(self, extent: np.ndarray) -> None:
        ok = np.all(np.isfinite(extent), axis=1)
        if ok.any():
            e = extent[ok]
            self.current.cover(e[:, 0].min(), e[:, 1].min(), e[:, 2].max(), e[:, 3].max())

    def _cover_grid(self, idx: np.ndarray, params: np.ndarray) -> None:
        """Cover the whole grid moved as these points moved: where the field will most likely go."""
        e = self._extent(idx, params)
        ok = np.all(np.isfinite(e), axis=1)
        if not ok.any():
            return
        e, c = e[ok], self.centres[idx[ok]]
        lo = self.centres.min(axis=0) - c.min(axis=0)
        hi = self.centres.max(axis=0) - c.max(axis=0)
        self.current.cover(e[:, 0].min() + lo[0], e[:, 1].min() + lo[1], e[:, 2].max() + hi[0], e[:, 3].max() + hi[1])

    def _beyond_crop(self, state: _State, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points of ``idx`` that left the current crop but not the image, and their extents."""
        out = idx[state.status[idx] == OUT_OF_IMAGE]
        if len(out) == 0 or self.current.whole:
            return out[:0], np.zeros((0, 4))
        e = self._extent(out, state.params[out])
        H, W = self.ref.shape
        t = _TAP[self.ref.settings.interpolation]
        inside = np.all(np.isfinite(e), axis=1) & (e[:, 0] >= t) & (e[:, 1] >= t) & (e[:, 2] < W - 2 - t) \
            & (e[:, 3] < H - 2 - t)
        return out[inside], e[inside]

    def _args(self):
        r, c, s = self.ref, self.current, self.ref.settings
        return (r.image, r.gx, r.gy, np.array(r.origin, np.int64), c.coef, c.origin, c.window, s.interpolation,
                self.centres)

    def _tail(self):
        s = self.ref.settings
        return (s.half, s.order, s.max_iterations, s.tolerance, self.projector, s.zncc_min - 0.5, self.min_std)

    def solve(self, idx: np.ndarray, guess: np.ndarray, state: _State) -> None:
        idx = np.asarray(idx, np.int64)
        guess = np.asarray(guess, float)
        self._cover_grid(idx, guess)
        todo, start = idx, guess
        while len(todo):
            state.params[todo] = start
            icgn(*self._args(), todo, self.chol, self.chol_ok, self.sums, state.params, *self._tail(), state.zncc, state.iters,
                 state.status)
            state.tried[todo] = True
            # Subsets that went beyond the crop (not the image): grow it and start them again.
            again, extent = self._beyond_crop(state, todo)
            self._cover(extent)
            order = np.argsort(idx, kind="stable")
            start = guess[order[np.searchsorted(idx[order], again)]]
            todo = again

    def propagate(self, state: _State) -> None:
        s = self.ref.settings
        good = np.flatnonzero(state.good(s.zncc_min))
        if len(good) == 0:
            return
        self._cover_grid(good, state.params[good])
        while True:
            before = state.tried.copy()
            propagate(self.imap, self.rows, self.cols, s.zncc_min, *self._args(), self.chol, self.chol_ok, self.sums, state.params,
                      *self._tail(), state.zncc, state.iters, state.status, state.tried)
            again, extent = self._beyond_crop(state, np.flatnonzero(state.tried & ~before))
            if len(again) == 0:
                return
            # Subsets went beyond the crop (not the image): grow it and propagate into them again.
            self._cover(extent)
            state.tried[again] = False
            state.status[again] = NOT_REACHED


def correlate(reference: np.ndarray, current: np.ndarray, settings: DICSettings = DICSettings(),
              roi: np.ndarray | None = None) -> DICResult:
    """2-D DIC between two grey images on a grid of subsets.

    Parameters
    ----------
    reference, current : (H, W) ndarray
        Grey images of the same size.
    settings : DICSettings
    roi : (H, W) bool ndarray, optional
        Where subsets may lie in ``reference``.

    Returns
    -------
    DICResult
        Per grid point: position in both images (px), displacement, ZNCC and validity.

    Raises
    ------
    InputError
        On images of different sizes, a bad setting or a grid that does not fit.
    """
    ref, cur = _grey(reference), _grey(current)
    if ref.shape[:2] != cur.shape[:2]:
        raise InputError(f"reference is {ref.shape[1]}x{ref.shape[0]} but current is {cur.shape[1]}x{cur.shape[0]}")
    return Reference.prepare(ref, settings, roi).match(cur)


__all__ = ["DICResult", "DICSettings", "NoSeedError", "Reference", "correlate", "roi_mask"]
