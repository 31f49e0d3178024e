"""One 2-D DIC run: a prepared reference matched against current images.

Prepare once (reference intensities, gradients, the grid of subsets), match many:
seeds by normalised cross-correlation search, IC-GN from there, then
reliability-guided propagation: the unsolved neighbours of solved points are solved
in waves, each taking as its starting guess the shape function of its
best-correlated solved neighbour. Points whose correlation or convergence fails are
invalid and seed nothing.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from pcstrain.dic.icgn import NOT_REACHED, OK, STATUS_TEXT, icgn, n_params, quadratic_projector, subset_hessians
from pcstrain.dic.interpolation import MARGIN, BSplineImage
from pcstrain.dic.preprocess import local_contrast, prefilter
from pcstrain.dic.roi import Grid, roi_mask, subset_grid
from pcstrain.errors import InputError

log = logging.getLogger(__name__)


class NoSeedError(InputError):
    """No subset of the reference correlates anywhere in the current image."""


@dataclass(frozen=True)
class DICSettings:
    """Correlation settings.

    ``zncc_min``: a point with lower ZNCC is invalid and does not propagate.
    ``tolerance``: convergence when the warp's update moves the subset by less than
    this (px, at its edge). ``search``: seed search radius in px (None: whole image).
    ``seeds``: how many candidate seeds to try per connected region before giving up.
    """

    subset: int = 31
    step: int = 10
    order: int = 1
    interpolation: int = 5
    max_iterations: int = 40
    tolerance: float = 1e-4
    zncc_min: float = 0.9
    prefilter_sigma: float = 0.0
    contrast_window: int | None = None
    search: int | None = None
    seeds: int = 5

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise InputError(f"--order {self.order}: choose 1 or 2")
        if self.interpolation not in MARGIN:
            raise InputError(f"interpolation {self.interpolation}: choose 3 (cubic) or 5 (quintic)")
        if not -1 <= self.zncc_min < 1:
            raise InputError(f"zncc_min {self.zncc_min} must be in [-1, 1)")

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

    def _col(self, k: int) -> np.ndarray:
        return np.where(self.valid, self.params[:, k], np.nan)

    @property
    def u(self) -> np.ndarray:
        return self._col(0)

    @property
    def v(self) -> np.ndarray:
        return self._col(3 if self.order == 1 else 6)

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


def _prepare_image(image: np.ndarray, settings: DICSettings) -> np.ndarray:
    img = np.asarray(image, np.float64)
    if img.ndim != 2:
        raise InputError(f"expected a grey image, got an array of shape {img.shape}")
    if settings.contrast_window:
        img = local_contrast(img, settings.contrast_window) * 255.0
    return prefilter(img, settings.prefilter_sigma)


@dataclass
class Reference:
    """A reference image prepared for matching: intensities, gradients, grid of subsets."""

    image: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    grid: Grid
    settings: DICSettings
    texture: np.ndarray = field(repr=False)
    #: Hessian factors per shape-function order, computed on first use and kept for every match.
    _factors: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def prepare(cls, image: np.ndarray, settings: DICSettings = DICSettings(), roi: np.ndarray | None = None,
                grid: Grid | None = None) -> "Reference":
        """``roi``: boolean mask for a new grid; ``grid``: explicit subset centres with their
        grid topology (e.g. material points carried over from an earlier reference)."""
        img = _prepare_image(image, settings)
        gx, gy = BSplineImage.from_image(img, settings.interpolation).gradients_at_pixels()
        if grid is None:
            mask = np.ones(img.shape, bool) if roi is None else roi
            grid = subset_grid(mask, settings.subset, settings.step, MARGIN[settings.interpolation] + 1)
        # Subset standard deviation: the texture that seeds are chosen by.
        mean = cv2.boxFilter(img, -1, (settings.subset, settings.subset), normalize=True)
        sq = cv2.boxFilter(img * img, -1, (settings.subset, settings.subset), normalize=True)
        std = np.sqrt(np.clip(sq - mean * mean, 0, None))
        texture = std[grid.centres[:, 1], grid.centres[:, 0]]
        return cls(img, gx, gy, grid, settings, texture)

    def hessian_factors(self) -> tuple[np.ndarray, np.ndarray]:
        """Cholesky factors (n, p, p) of the subsets' Gauss-Newton Hessians and their ok flags."""
        order = self.settings.order
        if order not in self._factors:
            n, npar = len(self.grid.centres), n_params(order)
            L = np.empty((n, npar, npar))
            ok = np.empty(n, np.bool_)
            subset_hessians(self.gx, self.gy, np.ascontiguousarray(self.grid.centres), self.settings.half, order, L, ok)
            self._factors[order] = (L, ok)
        return self._factors[order]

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
        cur = _prepare_image(current, s)
        if cur.shape != self.image.shape:
            raise InputError(f"current image is {cur.shape[1]}x{cur.shape[0]}, the reference is "
                             f"{self.image.shape[1]}x{self.image.shape[0]}")
        coef = BSplineImage.from_image(cur, s.interpolation).coef
        n = len(self.grid.centres)
        npar = n_params(s.order)
        state = _State(n, npar)
        solver = _Solver(self, coef)
        if guess is not None:
            guess = np.asarray(guess, float)
            if guess.shape != (n, npar):
                raise InputError(f"initial guess must have shape ({n}, {npar}), got {guess.shape}")
            solver.solve(np.arange(n), guess, state)
            # Points the guess did not bring home get another try from solved neighbours.
            state.tried &= state.good(s.zncc_min)
            self._propagate(solver, state)
        if initial is not None:
            idx, params = initial
            if len(idx):
                solver.solve(np.asarray(idx, np.int64), np.asarray(params, float), state)
                self._propagate(solver, state)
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
                self._seed(cur, solver, state, members)
            except NoSeedError:
                if len(regions) == 1 and guess is None and initial is None and not lost_ok:
                    raise
                log.warning("a region of %d points found no seed; its points are invalid", len(members))
                continue
            self._propagate(solver, state)
        valid = state.tried & (state.status == OK) & (state.zncc >= s.zncc_min)
        return DICResult(self.grid.centres.copy(), state.params, state.zncc, valid, state.status, state.iters, s.order,
                         self.grid)

    def _components(self) -> np.ndarray:
        from scipy.ndimage import label

        imap = self.grid.index_map()
        lab, _ = label(imap >= 0)
        return lab[self.grid.rows, self.grid.cols]

    def _seed(self, cur: np.ndarray, solver: "_Solver", state: "_State", members: np.ndarray) -> None:
        """Search the best-textured points of ``members`` in ``cur`` until one correlates."""
        s = self.settings
        candidates = members[np.argsort(-self.texture[members])]
        tried = []
        for k in candidates[: s.seeds]:
            if self.texture[k] <= 0:
                break
            cx, cy = self.grid.centres[k]
            dx, dy, best = self._search(cur, int(cx), int(cy))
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

    def _search(self, cur: np.ndarray, cx: int, cy: int) -> tuple[float, float, float]:
        """Integer displacement of the subset at (cx, cy) by normalised cross-correlation.

        Nearby first (most motions are small); if nothing there correlates, over the
        whole search area on a 2x reduced image, refined at full resolution.
        """
        s = self.settings
        h = s.half
        H, W = cur.shape
        tpl = self.image[cy - h:cy + h + 1, cx - h:cx + h + 1].astype(np.float32)

        def match(x0, y0, x1, y1, level=1):
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
            if x1 - x0 < s.subset or y1 - y0 < s.subset:
                return 0, 0, -1.0
            win = cur[y0:y1, x0:x1].astype(np.float32)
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

    def _propagate(self, solver: "_Solver", state: "_State") -> None:
        s = self.settings
        imap = self.grid.index_map()
        rows, cols = self.grid.rows, self.grid.cols
        R, C = imap.shape
        good = state.good(s.zncc_min)
        front = np.flatnonzero(good)
        npar = state.params.shape[1]
        while len(front):
            cand, src = [], []
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                r, c = rows[front] + dr, cols[front] + dc
                ok = (r >= 0) & (r < R) & (c >= 0) & (c < C)
                nb = np.full(len(front), -1)
                nb[ok] = imap[r[ok], c[ok]]
                sel = nb >= 0
                sel[sel] = ~state.tried[nb[sel]]
                cand.append(nb[sel])
                src.append(front[sel])
            cand = np.concatenate(cand)
            src = np.concatenate(src)
            if len(cand) == 0:
                break
            # Each candidate starts from its best-correlated solved neighbour.
            order = np.lexsort((-state.zncc[src], cand))
            cand, src = cand[order], src[order]
            first = np.concatenate([[True], cand[1:] != cand[:-1]])
            cand, src = cand[first], src[first]
            d = (self.grid.centres[cand] - self.grid.centres[src]).astype(float)
            guess = _shift_guess(state.params[src], d, s.order, npar)
            solver.solve(cand, guess, state)
            front = cand[state.good(s.zncc_min)[cand]]


def _shift_guess(p: np.ndarray, d: np.ndarray, order: int, npar: int) -> np.ndarray:
    """A neighbour's shape function re-expressed at an offset d = (dx, dy) from its centre."""
    g = p.copy()
    dx, dy = d[:, 0], d[:, 1]
    if order == 1:
        g[:, 0] += p[:, 1] * dx + p[:, 2] * dy
        g[:, 3] += p[:, 4] * dx + p[:, 5] * dy
    else:
        for o in (0, 6):
            g[:, o] += p[:, o + 1] * dx + p[:, o + 2] * dy + 0.5 * p[:, o + 3] * dx ** 2 + p[:, o + 4] * dx * dy \
                + 0.5 * p[:, o + 5] * dy ** 2
            g[:, o + 1] += p[:, o + 3] * dx + p[:, o + 4] * dy
            g[:, o + 2] += p[:, o + 4] * dx + p[:, o + 5] * dy
    return g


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


class _Solver:
    def __init__(self, ref: Reference, coef: np.ndarray) -> None:
        self.ref = ref
        self.coef = coef
        self.projector = quadratic_projector(ref.settings.half)
        self.chol, self.chol_ok = ref.hessian_factors()

    def solve(self, idx: np.ndarray, guess: np.ndarray, state: _State) -> None:
        s = self.ref.settings
        n = len(idx)
        npar = n_params(s.order)
        p = np.empty((n, npar))
        z = np.empty(n)
        it = np.empty(n, np.int64)
        st = np.empty(n, np.int64)
        icgn(self.ref.image, self.ref.gx, self.ref.gy, self.coef, s.interpolation,
             np.ascontiguousarray(self.ref.grid.centres[idx]), self.chol[idx], self.chol_ok[idx],
             np.ascontiguousarray(guess, float), s.half, s.order,
             s.max_iterations, s.tolerance, self.projector, s.zncc_min - 0.5, p, z, it, st)
        state.params[idx] = p
        state.zncc[idx] = z
        state.iters[idx] = it
        state.status[idx] = st
        state.tried[idx] = True


def correlate(reference: np.ndarray, current: np.ndarray, settings: DICSettings = DICSettings(),
              roi: np.ndarray | None = None) -> DICResult:
    """2-D DIC between two grey images on a grid of subsets (see :class:`DICSettings`)."""
    ref = np.asarray(reference, float)
    cur = np.asarray(current, float)
    if ref.shape != cur.shape:
        raise InputError(f"reference is {ref.shape[1]}x{ref.shape[0]} but current is {cur.shape[1]}x{cur.shape[0]}")
    return Reference.prepare(ref, settings, roi).match(cur)


__all__ = ["DICResult", "DICSettings", "NoSeedError", "Reference", "correlate", "roi_mask"]
