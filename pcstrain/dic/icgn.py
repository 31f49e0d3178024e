"""Inverse-compositional Gauss-Newton (IC-GN) subset matching with the ZNSSD criterion.

For each subset the reference intensities, gradients and the Gauss-Newton Hessian
are computed once; every iteration then makes one pass over the warped subset,
sampling the current image (B-spline) and accumulating the few sums the ZNSSD
gradient needs (the reference side of it is precomputed), and solves a 6x6 (first
order) or 12x12 (second order) system. The first-order warp is updated by exact
inverse composition of affine maps. The second-order warp is updated by composing
with the first-order inverse of the increment and re-projecting the result onto the
quadratic basis over the subset, which converges to the same solution (the
increment vanishes there).

Parameter order: first order (u, ux, uy, v, vx, vy); second order
(u, ux, uy, uxx, uxy, uyy, v, vx, vy, vxx, vxy, vyy), with
u(dx, dy) = u + ux dx + uy dy + uxx dx^2 / 2 + uxy dx dy + uyy dy^2 / 2.

Images are passed as crops: ``origin`` (x0, y0) is the image position of a crop's
pixel [0, 0], so subset centres and warps stay in whole-image pixels. Samples of the
current image are taken only inside ``window`` (x0, y0, x1, y1), the part of its crop
whose coefficients are the whole image's; a subset warped beyond it has left the image.
"""
from __future__ import annotations

import numba
import numpy as np

from pcstrain.dic.interpolation import FAST as _FAST
from pcstrain.dic.interpolation import cubic_weights, quintic_weights


#: Status codes per point.
OK, NOT_CONVERGED, OUT_OF_IMAGE, NO_TEXTURE, SINGULAR, NOT_REACHED = 0, 1, 2, 3, 4, 5
STATUS_TEXT = {OK: "ok", NOT_CONVERGED: "did not converge", OUT_OF_IMAGE: "left the image",
               NO_TEXTURE: "no texture", SINGULAR: "singular system", NOT_REACHED: "not reached"}

#: Subsets whose intensity spread (RMS) is below this fraction of the image's grey-level
#: range have no usable texture (half a grey level of an 8-bit image).
MIN_TEXTURE = 0.5 / 255.0

#: Shape-function basis per order: (weight, power of dx, power of dy) of each term.
_BASIS = {1: np.array([[1.0, 0, 0], [1.0, 1, 0], [1.0, 0, 1]]),
          2: np.array([[1.0, 0, 0], [1.0, 1, 0], [1.0, 0, 1], [0.5, 2, 0], [1.0, 1, 1], [0.5, 0, 2]])}


def n_params(order: int) -> int:
    return 6 if order == 1 else 12


def basis(order: int) -> np.ndarray:
    """(terms, 3) weight and powers of dx, dy of the shape-function basis."""
    return _BASIS[order]


def quadratic_projector(half: int) -> np.ndarray:
    """Least-squares projection (6, 5, 5) of each monomial x^i y^j (i + j <= 4) over a subset
    onto the quadratic basis (1, dx, dy, dx^2/2, dx dy, dy^2/2)."""
    d = np.arange(-half, half + 1, dtype=float)
    dy, dx = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
    B = np.column_stack([np.ones(dx.size), dx, dy, 0.5 * dx ** 2, dx * dy, 0.5 * dy ** 2])
    pinv = np.linalg.pinv(B)
    out = np.zeros((6, 5, 5))
    for i in range(5):
        for j in range(5 - i):
            out[:, i, j] = pinv @ (dx ** i * dy ** j)
    return out


@numba.njit(cache=True, inline="always")
def _quadratic(c, o, sign, out):
    """Coefficients out[i, j] of x^i y^j for sign * (c[o] + c[o+1] x + ... + c[o+5] y^2 / 2)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    out[0, 0] = sign * c[o]
    out[1, 0] = sign * c[o + 1]
    out[0, 1] = sign * c[o + 2]
    out[2, 0] = sign * 0.5 * c[o + 3]
    out[1, 1] = sign * c[o + 4]
    out[0, 2] = sign * 0.5 * c[o + 5]


@numba.njit(cache=True, inline="always")
def _product(a, b, out):
    for i in range(5):
        for j in range(5):
            out[i, j] = 0.0
    for i in range(3):
        for j in range(3 - i):
            for k in range(3):
                for l in range(3 - k):
                    out[i + k, j + l] += a[i, j] * b[k, l]


@numba.njit(cache=True)
def _compose_quadratic(p, dp, moments, X, Y, XX, XY, YY, V):
    """p <- the least-squares quadratic over the subset of the displacement of W(p)(x - d(x)),
    d the increment: the same fit as sampling it at every pixel, in a few hundred operations."""
    _quadratic(dp, 0, -1.0, X)
    _quadratic(dp, 6, -1.0, Y)
    X[1, 0] += 1.0  # X = x - ddx(x, y)
    Y[0, 1] += 1.0  # Y = y - ddy(x, y)
    _product(X, X, XX)
    _product(X, Y, XY)
    _product(Y, Y, YY)
    for c in range(2):
        o = 6 * c
        for i in range(5):
            for j in range(5):
                V[i, j] = 0.5 * p[o + 3] * XX[i, j] + p[o + 4] * XY[i, j] + 0.5 * p[o + 5] * YY[i, j]
        for i in range(3):
            for j in range(3):
                V[i, j] += p[o + 1] * X[i, j] + p[o + 2] * Y[i, j]
        V[0, 0] += p[o]
        # The displacement is W(x) - x: subtract the increment's own displacement d(x).
        V[0, 0] -= dp[o]
        V[1, 0] -= dp[o + 1]
        V[0, 1] -= dp[o + 2]
        V[2, 0] -= 0.5 * dp[o + 3]
        V[1, 1] -= dp[o + 4]
        V[0, 2] -= 0.5 * dp[o + 5]
        for a in range(6):
            acc = 0.0
            for i in range(5):
                for j in range(5 - i):
                    acc += moments[a, i, j] * V[i, j]
            p[o + a] = acc


@numba.njit(parallel=True, cache=True)
def subset_std(img, origin, centres, half, out):
    """Intensity standard deviation of every subset (its texture)."""
    m = (2 * half + 1) ** 2
    for k in numba.prange(centres.shape[0]):
        x = centres[k, 0] - origin[0]
        y = centres[k, 1] - origin[1]
        s = 0.0
        for j in range(-half, half + 1):
            for i in range(-half, half + 1):
                s += img[y + j, x + i]
        mean = s / m
        ss = 0.0
        for j in range(-half, half + 1):
            for i in range(-half, half + 1):
                d = img[y + j, x + i] - mean
                ss += d * d
        out[k] = np.sqrt(ss / m)


@numba.njit(cache=True)
def _cholesky(H, L):
    """Lower Cholesky factor of the symmetric H (lower triangle used); False if H is not positive definite."""
    n = H.shape[0]
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.0
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@numba.njit(cache=True, inline="always")
def _cho_solve(L, b, z, out):
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * z[k]
        z[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = z[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@numba.njit(cache=True, inline="always")
def _add_row(out, c, j, order, r0, r1, r2):
    """Add one subset row's sums r_k = sum_i v i^k (v a gradient times a weight) to the J_a sums."""
    out[c] += r0
    out[c + 1] += r1
    out[c + 2] += j * r0
    if order == 2:
        out[c + 3] += 0.5 * r2
        out[c + 4] += j * r1
        out[c + 5] += 0.5 * j * j * r0


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _row5(c, o, a0, a1, a2, a3, a4, a5):
    return (a0 * c[o] + a1 * c[o + np.uint64(1)] + a2 * c[o + np.uint64(2)] + a3 * c[o + np.uint64(3)]
            + a4 * c[o + np.uint64(4)] + a5 * c[o + np.uint64(5)])


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _row3(c, o, a0, a1, a2, a3):
    return a0 * c[o] + a1 * c[o + np.uint64(1)] + a2 * c[o + np.uint64(2)] + a3 * c[o + np.uint64(3)]


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _row_warp(p, order, cx, cy, j):
    """Warped position of pixel i of subset row j: x = x0 + i (x1 + i x2), y likewise (crop px)."""
    nb = 3 if order == 1 else 6
    x0 = cx + p[0] + p[2] * j
    x1 = 1.0 + p[1]
    y0 = cy + j + p[nb] + p[nb + 2] * j
    y1 = p[nb + 1]
    x2 = y2 = 0.0
    if order == 2:
        x0 += 0.5 * p[5] * j * j
        x1 += p[4] * j
        x2 = 0.5 * p[3]
        y0 += 0.5 * p[11] * j * j
        y1 += p[10] * j
        y2 = 0.5 * p[9]
    return x0, x1, x2, y0, y1, y2


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _row_inside(a0, a1, a2, half, lo, hi):
    """Whether floor(a0 + i (a1 + i a2)) lies in [lo, hi] for every i in -half..half: the
    extremes of the quadratic are at the row's ends or at the samples either side of its vertex."""
    for e in (-half, half):
        v = a0 + e * (a1 + e * a2)
        if v < lo or v >= hi + 1:
            return False
    if a2 != 0.0:
        t = -a1 / (2.0 * a2)
        if -half < t < half:
            for e in (np.floor(t), np.floor(t) + 1.0):
                v = a0 + e * (a1 + e * a2)
                if v < lo or v >= hi + 1:
                    return False
    return True


@numba.njit(cache=True, fastmath=_FAST)
def _pass(coef, w, interp, window, half, order, p, cx, cy, ref, gx, gy, rx, ry, fm, acc):
    """:func:`_sweep` compiled once per interpolation and warp order, each a constant there, so its
    sampling loop holds no branch on them (and numba can vectorise it)."""
    if interp == 5:
        if order == 1:
            return _sweep(coef, w, 5, window, half, 1, p, cx, cy, ref, gx, gy, rx, ry, fm, acc)
        return _sweep(coef, w, 5, window, half, 2, p, cx, cy, ref, gx, gy, rx, ry, fm, acc)
    if order == 1:
        return _sweep(coef, w, 3, window, half, 1, p, cx, cy, ref, gx, gy, rx, ry, fm, acc)
    return _sweep(coef, w, 3, window, half, 2, p, cx, cy, ref, gx, gy, rx, ry, fm, acc)


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _key(x0, x1, x2, y0, y1, y2, half, ii):
    """Where pixel ii of a row takes its taps: floor(x) - ii and floor(y)."""
    i = float(ii - half)
    return int(np.floor(x0 + i * (x1 + i * x2))) - ii, int(np.floor(y0 + i * (y1 + i * y2)))


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _run_end(x0, x1, x2, y0, y1, y2, half, lo, hi):
    """The last pixel of lo..hi whose taps are those of pixel lo shifted by its index, by bisection
    (both keys are monotone there: no vertex of the warp's quadratics lies inside), and lo's key."""
    kx, ky = _key(x0, x1, x2, y0, y1, y2, half, lo)
    ex, ey = _key(x0, x1, x2, y0, y1, y2, half, hi)
    if ex == kx and ey == ky:
        return hi, kx, ky
    while hi - lo > 1:
        m = (lo + hi) // 2
        ex, ey = _key(x0, x1, x2, y0, y1, y2, half, m)
        if ex == kx and ey == ky:
            lo = m
        else:
            hi = m
    return lo, kx, ky


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _vertex(a1, a2, half, side):
    """The last pixel before the vertex of i -> a1 i + a2 i^2 (side if there is none inside the row)."""
    if a2 == 0.0:
        return side
    t = -a1 / (2.0 * a2) + half
    return int(np.floor(t)) if 0.0 <= t < side else side


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _span(coef, o0, w, interp, order, lo, hi, keep, masked, ax, bx, cx_, ay, by, cy_, i, rr, rgx, rgy, c0, fm, sums):
    """Add pixels lo..hi-1 of a run (taps at flat offset o0 + ii) to ``sums``; with ``masked`` only
    those from ``keep`` on. Fractions x - floor(x) = ax + i (bx + i cx_) (y likewise) are polynomials
    in i, so the loop holds no floor and its loads are contiguous: it runs four pixels a step."""
    uw1 = np.uint64(w)
    uw2 = np.uint64(2 * w)
    uw3 = np.uint64(3 * w)
    uw4 = np.uint64(4 * w)
    uw5 = np.uint64(5 * w)
    s0, s1, s2, a0, a1, a2, b0, b1, b2 = sums
    for ii in range(lo, hi):
        o = o0 + np.uint64(ii)
        tx = ax + i * (bx + i * cx_)
        ty = ay + i * (by + i * cy_)
        if interp == 5:
            u0, u1, u2, u3, u4, u5 = quintic_weights(tx)
            v0, v1, v2, v3, v4, v5 = quintic_weights(ty)
            g = v0 * _row5(coef, o, u0, u1, u2, u3, u4, u5)
            g += v1 * _row5(coef, o + uw1, u0, u1, u2, u3, u4, u5)
            g += v2 * _row5(coef, o + uw2, u0, u1, u2, u3, u4, u5)
            g += v3 * _row5(coef, o + uw3, u0, u1, u2, u3, u4, u5)
            g += v4 * _row5(coef, o + uw4, u0, u1, u2, u3, u4, u5)
            g += v5 * _row5(coef, o + uw5, u0, u1, u2, u3, u4, u5)
            g *= 1.0 / 14400.0  # the weights' scale, squared
        else:
            u0, u1, u2, u3 = cubic_weights(tx)
            v0, v1, v2, v3 = cubic_weights(ty)
            g = v0 * _row3(coef, o, u0, u1, u2, u3)
            g += v1 * _row3(coef, o + uw1, u0, u1, u2, u3)
            g += v2 * _row3(coef, o + uw2, u0, u1, u2, u3)
            g += v3 * _row3(coef, o + uw3, u0, u1, u2, u3)
            g *= 1.0 / 36.0
        g -= fm
        if masked:
            g *= 1.0 if ii >= keep else 0.0
        c = c0 + ii
        s0 += g
        s1 += g * g
        s2 += (rr[c] - fm) * g
        gx_ = rgx[c] * g
        gy_ = rgy[c] * g
        a0 += gx_
        a1 += gx_ * i
        b0 += gy_
        b1 += gy_ * i
        if order == 2:
            a2 += gx_ * i * i
            b2 += gy_ * i * i
        i += 1.0
    return s0, s1, s2, a0, a1, a2, b0, b1, b2


@numba.njit(cache=True, inline="always", fastmath=_FAST)
def _sweep(coef, w, interp, window, half, order, p, cx, cy, ref, gx, gy, rx, ry, fm, acc):
    """One pass over the warped subset: samples g of the current image and the sums
    acc = (sum g, sum g^2, sum f g, sum fx g phi_a ..., sum fy g phi_a ...), with f = ref - fm the
    zero-mean reference subset at crop pixel (rx, ry), fx, fy its gradients, and g less ``fm``
    (which keeps the sums well conditioned). (cx, cy): subset centre in the current crop's
    pixels. Returns False if a sample falls outside ``window``; every row is checked before it
    is sampled, so the sampling loop has no exit.

    Each row is cut into runs of pixels whose taps are the same shifted by the pixel's index
    (a first-order warp of small strain and rotation: one run, or two); a run is sampled four
    pixels a step (:func:`_span`), its last few as four ending at its end, those done already
    weighted zero."""
    side = 2 * half + 1
    nb = 3 if order == 1 else 6
    for a in range(acc.size):
        acc[a] = 0.0
    tap = 2 if interp == 5 else 1
    for jj in range(side):
        j = float(jj - half)
        x0, x1, x2, y0, y1, y2 = _row_warp(p, order, cx, cy, j)
        if not (_row_inside(x0, x1, x2, half, window[0], window[2])
                and _row_inside(y0, y1, y2, half, window[1], window[3])):
            return False
        rr = ref[ry - half + jj]
        rgx = gx[ry - half + jj]
        rgy = gy[ry - half + jj]
        # Taps move monotonically between the vertices of the warp's quadratics (none at first order).
        vx = _vertex(x1 - 1.0, x2, half, side)
        vy = _vertex(y1, y2, half, side)
        sums = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        lo = 0
        while lo < side:
            stop = side - 1
            if lo <= vx < stop:
                stop = vx
            if lo <= vy < stop:
                stop = vy
            hi, dx, iy = _run_end(x0, x1, x2, y0, y1, y2, half, lo, stop)
            o0 = np.uint64((iy - tap) * w + dx - tap)
            ax = x0 - float(dx + half)
            ay = y0 - float(iy)
            n = hi + 1 - lo
            q = hi + 1 if n < 4 else lo + (n & ~3)
            sums = _span(coef, o0, w, interp, order, lo, q, lo, False, ax, x1 - 1.0, x2, ay, y1, y2,
                         float(lo - half), rr, rgx, rgy, rx - half, fm, sums)
            if q <= hi:
                sums = _span(coef, o0, w, interp, order, hi - 3, hi + 1, q, True, ax, x1 - 1.0, x2, ay, y1, y2,
                             float(hi - 3 - half), rr, rgx, rgy, rx - half, fm, sums)
            lo = hi + 1
        s0, s1, s2, a0, a1, a2, b0, b1, b2 = sums
        acc[0] += s0
        acc[1] += s1
        acc[2] += s2
        _add_row(acc, 3, j, order, a0, a1, a2)
        _add_row(acc, 3 + nb, j, order, b0, b1, b2)
    return True


@numba.njit(cache=True, fastmath=_FAST)
def _reference(ref, gx, gy, rx, ry, half, terms, H, out):
    """What the subset at crop pixel (rx, ry) needs of the reference, in one pass over its pixels:
    the Gauss-Newton Hessian H (sums of fx^2, fx fy and fy^2 times the monomials dx^a dy^b,
    a + b <= twice the order, assembled per basis pair) and the reference halves of the ZNSSD
    gradient, out = (mean f, norm of f - mean, sum J_a (f - mean) ..., sum J_a ...), J_a the
    steepest-descent images."""
    side = 2 * half + 1
    nb = terms.shape[0]
    order = 1 if nb == 3 else 2
    npar = 2 * nb
    deg = 2 * order  # highest power in the products of two terms
    M = np.zeros((3, deg + 1, deg + 1))
    R = np.empty((3, deg + 1))
    Jf = out[2:2 + npar]
    J1 = out[2 + npar:2 + 2 * npar]
    Jf[:] = 0.0
    J1[:] = 0.0
    fsum = 0.0
    for jj in range(side):
        j = float(jj - half)
        rr = ref[ry - half + jj]
        rgx = gx[ry - half + jj]
        rgy = gy[ry - half + jj]
        R[:] = 0.0
        a0 = a1 = a2 = b0 = b1 = b2 = 0.0
        c0 = c1 = c2 = d0 = d1 = d2 = 0.0
        for ii in range(side):
            i = float(ii - half)
            v = rr[rx - half + ii]
            ex = rgx[rx - half + ii]
            ey = rgy[rx - half + ii]
            fsum += v
            a0 += ex
            a1 += ex * i
            b0 += ey
            b1 += ey * i
            c0 += ex * v
            c1 += ex * v * i
            d0 += ey * v
            d1 += ey * v * i
            if order == 2:
                a2 += ex * i * i
                b2 += ey * i * i
                c2 += ex * v * i * i
                d2 += ey * v * i * i
            xx = ex * ex
            xy = ex * ey
            yy = ey * ey
            t = 1.0
            for k in range(deg + 1):
                R[0, k] += xx * t
                R[1, k] += xy * t
                R[2, k] += yy * t
                t *= i
        _add_row(J1, 0, j, order, a0, a1, a2)
        _add_row(J1, nb, j, order, b0, b1, b2)
        _add_row(Jf, 0, j, order, c0, c1, c2)
        _add_row(Jf, nb, j, order, d0, d1, d2)
        t = 1.0
        for e in range(deg + 1):
            for k in range(deg + 1 - e):
                for q in range(3):
                    M[q, k, e] += R[q, k] * t
            t *= j
    for a in range(nb):
        for b in range(nb):
            w = terms[a, 0] * terms[b, 0]
            pi = int(terms[a, 1] + terms[b, 1])
            pj = int(terms[a, 2] + terms[b, 2])
            H[a, b] = w * M[0, pi, pj]
            H[a, nb + b] = w * M[1, pi, pj]
            H[nb + a, b] = w * M[1, pi, pj]
            H[nb + a, nb + b] = w * M[2, pi, pj]
    fm = fsum / (side * side)
    ss = 0.0
    for jj in range(side):
        rr = ref[ry - half + jj]
        for ii in range(side):
            d = rr[rx - half + ii] - fm
            ss += d * d
    for a in range(npar):
        Jf[a] -= fm * J1[a]  # sum J_a (f - fm)
    out[0] = fm
    out[1] = np.sqrt(ss)


@numba.njit(parallel=True, cache=True)
def subset_factors(ref, gx, gy, origin, centres, half, terms, L_out, ok_out, sums_out):
    """Per subset: the Cholesky factor of its Gauss-Newton Hessian (``L_out``, ``ok_out`` False where
    it is not positive definite) and its reference sums (row of ``sums_out``, 2 + 2 n_params wide:
    mean, spread and ZNSSD gradient halves, see :func:`_reference`). Both depend on the reference
    alone, so a reference prepared once serves every current image."""
    npar = 2 * terms.shape[0]
    for k in numba.prange(centres.shape[0]):
        H = np.empty((npar, npar))
        _reference(ref, gx, gy, centres[k, 0] - origin[0], centres[k, 1] - origin[1], half, terms, H, sums_out[k])
        ok_out[k] = _cholesky(H, L_out[k])


@numba.njit(cache=True, fastmath=_FAST)
def _update(p, dp, order, half, projector, X, Y, XX, XY, YY, V):
    """Warp p <- p composed with the inverse of the increment dp; returns the increment's size
    (px at the subset's edge), or -1 where the increment is singular."""
    if order == 1:
        # Affine: W(p) <- W(p) o W(dp)^-1, both as 3x3 matrices.
        a11 = 1.0 + dp[1]
        a12 = dp[2]
        a13 = dp[0]
        a21 = dp[4]
        a22 = 1.0 + dp[5]
        a23 = dp[3]
        det = a11 * a22 - a12 * a21
        if abs(det) < 1e-12:
            return -1.0
        i11 = a22 / det
        i12 = -a12 / det
        i21 = -a21 / det
        i22 = a11 / det
        i13 = -(i11 * a13 + i12 * a23)
        i23 = -(i21 * a13 + i22 * a23)
        b11 = 1.0 + p[1]
        b12 = p[2]
        b13 = p[0]
        b21 = p[4]
        b22 = 1.0 + p[5]
        b23 = p[3]
        p[1] = b11 * i11 + b12 * i21 - 1.0
        p[2] = b11 * i12 + b12 * i22
        p[0] = b11 * i13 + b12 * i23 + b13
        p[4] = b21 * i11 + b22 * i21
        p[5] = b21 * i12 + b22 * i22 - 1.0
        p[3] = b21 * i13 + b22 * i23 + b23
        step = (dp[0] * dp[0] + dp[3] * dp[3]
                + half * half * (dp[1] * dp[1] + dp[2] * dp[2] + dp[4] * dp[4] + dp[5] * dp[5]))
    else:
        # W_new(x) = W(p)(x - d(x)), d the increment's displacement: a quartic in
        # (x, y), refitted onto the quadratic basis through the subset's moments.
        _compose_quadratic(p, dp, projector, X, Y, XX, XY, YY, V)
        step = dp[0] * dp[0] + dp[6] * dp[6]
        for a in (1, 2, 7, 8):
            step += half * half * dp[a] * dp[a]
        for a in (3, 4, 5, 9, 10, 11):
            step += 0.25 * half ** 4 * dp[a] * dp[a]
    return np.sqrt(step)


@numba.njit(cache=True, fastmath=_FAST)
def _solve(ref, gx, gy, rx, ry, coef, window, interp, cx, cy, L, sums, p, half, order, max_iter, tol, projector,
           zfloor, min_std):
    """IC-GN for one subset: reference crop pixel (rx, ry), current crop position (cx, cy) of its
    centre, its Hessian factor ``L`` and reference sums ``sums`` (:func:`subset_factors`), warp ``p``
    updated in place. Returns (zncc, iterations, status)."""
    side = 2 * half + 1
    m = side * side
    npar = L.shape[0]
    fm = sums[0]
    df = sums[1]
    Jf = sums[2:2 + npar]
    J1 = sums[2 + npar:2 + 2 * npar]
    if df <= min_std * np.sqrt(m):
        return np.nan, 0, NO_TEXTURE
    acc = np.empty(3 + npar)
    bvec = np.empty(npar)
    zbuf = np.empty(npar)
    dp = np.empty(npar)
    X = np.empty((3, 3))
    Y = np.empty((3, 3))
    XX = np.empty((5, 5))
    XY = np.empty((5, 5))
    YY = np.empty((5, 5))
    V = np.empty((5, 5))
    w = coef.shape[1]
    flat = coef.ravel()
    zn = np.nan
    for it in range(1, max_iter + 1):
        if not _pass(flat, w, interp, window, half, order, p, cx, cy, ref, gx, gy, rx, ry, fm, acc):
            return zn, it, OUT_OF_IMAGE
        gm = acc[0] / m
        dg2 = acc[1] - acc[0] * gm
        if dg2 <= (1e-9 * df) ** 2:
            return zn, it, NO_TEXTURE
        dg = np.sqrt(dg2)
        zn = acc[2] / (df * dg)  # sum f (g - gm) = sum f g: f is zero-mean
        if it > 10 and zn < zfloor:
            return zn, it, NOT_CONVERGED  # hopeless: not converging towards a match
        ratio = df / dg
        for a in range(npar):
            bvec[a] = Jf[a] - ratio * (acc[3 + a] - gm * J1[a])
        # dp = -H^-1 J^T (f - ratio g) minimises ||f(W(dp)) - ratio g||; the warp
        # then moves by the inverse of that increment.
        _cho_solve(L, bvec, zbuf, dp)
        for a in range(npar):
            dp[a] = -dp[a]
        step = _update(p, dp, order, half, projector, X, Y, XX, XY, YY, V)
        if step < 0:
            return zn, it, SINGULAR
        if step < tol:
            return zn, it, OK
    return zn, max_iter, NOT_CONVERGED


@numba.njit(parallel=True, cache=True, nogil=True)
def icgn(ref, gx, gy, ref_origin, coef, cur_origin, window, interp, centres, idx, chol, chol_ok, sums, params, half,
         order, max_iter, tol, projector, zfloor, min_std, zncc_out, iter_out, status_out):
    """Solve the subsets ``idx`` of ``centres`` (n, 2) integer image (x, y), each starting from and
    writing back its row of ``params``; per point results go to the ``*_out`` arrays (length n).

    ``chol``, ``chol_ok``, ``sums``: the subsets' Hessian factors and reference sums from
    :func:`subset_factors`.
    A subset still correlating below ``zfloor`` after ten iterations is given up;
    one with an intensity spread below ``min_std`` has no texture.
    """
    for t in numba.prange(idx.size):
        k = idx[t]
        if not chol_ok[k]:
            zncc_out[k] = np.nan
            iter_out[k] = 0
            status_out[k] = SINGULAR
            continue
        z, it, st = _solve(ref, gx, gy, centres[k, 0] - ref_origin[0], centres[k, 1] - ref_origin[1], coef, window,
                           interp, float(centres[k, 0] - cur_origin[0]), float(centres[k, 1] - cur_origin[1]),
                           chol[k], sums[k], params[k], half, order, max_iter, tol, projector, zfloor, min_std)
        zncc_out[k] = z
        iter_out[k] = it
        status_out[k] = st


@numba.njit(cache=True)
def shift_guess(p, dx, dy, order, out):
    """A neighbour's shape function ``p`` re-expressed at an offset (dx, dy) from its centre."""
    out[:] = p
    if order == 1:
        out[0] += p[1] * dx + p[2] * dy
        out[3] += p[4] * dx + p[5] * dy
    else:
        for o in (0, 6):
            out[o] += p[o + 1] * dx + p[o + 2] * dy + 0.5 * p[o + 3] * dx * dx + p[o + 4] * dx * dy \
                + 0.5 * p[o + 5] * dy * dy
            out[o + 1] += p[o + 3] * dx + p[o + 4] * dy
            out[o + 2] += p[o + 4] * dx + p[o + 5] * dy


@numba.njit(cache=True, nogil=True)
def propagate(imap, rows, cols, zncc_min, ref, gx, gy, ref_origin, coef, cur_origin, window, interp, centres, chol,
              chol_ok, sums, params, half, order, max_iter, tol, projector, zfloor, min_std, zncc, iters, status, tried):
    """Reliability-guided propagation in waves: the untried grid neighbours of the points solved
    well in the last wave are solved next (in parallel), each starting from the shape function of
    its best-correlated well-solved neighbour. The order is fixed by the grid, so results do
    not depend on the number of threads."""
    n = centres.shape[0]
    R, C = imap.shape
    good = tried & (status == OK) & (zncc >= zncc_min)
    front = np.flatnonzero(good)
    queued = np.zeros(n, np.bool_)
    cand = np.empty(n, np.int64)
    dr = (1, -1, 0, 0)
    dc = (0, 0, 1, -1)
    while front.size:
        nc = 0
        for k in front:
            for d in range(4):
                r = rows[k] + dr[d]
                c = cols[k] + dc[d]
                if r < 0 or r >= R or c < 0 or c >= C:
                    continue
                nb = imap[r, c]
                if nb >= 0 and not tried[nb] and not queued[nb]:
                    queued[nb] = True
                    cand[nc] = nb
                    nc += 1
        if nc == 0:
            break
        wave = cand[:nc].copy()
        for k in wave:
            best = -1
            bz = -np.inf
            for d in range(4):
                r = rows[k] + dr[d]
                c = cols[k] + dc[d]
                if r < 0 or r >= R or c < 0 or c >= C:
                    continue
                s = imap[r, c]
                if s >= 0 and good[s] and zncc[s] > bz:
                    best = s
                    bz = zncc[s]
            shift_guess(params[best], float(centres[k, 0] - centres[best, 0]), float(centres[k, 1] - centres[best, 1]),
                        order, params[k])
            tried[k] = True
        icgn(ref, gx, gy, ref_origin, coef, cur_origin, window, interp, centres, wave, chol, chol_ok, sums, params,
             half, order, max_iter, tol, projector, zfloor, min_std, zncc, iters, status)
        nf = 0
        for k in wave:
            good[k] = (status[k] == OK) and (zncc[k] >= zncc_min)
            if good[k]:
                cand[nf] = k
                nf += 1
        front = cand[:nf].copy()
