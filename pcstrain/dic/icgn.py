"""Inverse-compositional Gauss-Newton (IC-GN) subset matching with the ZNSSD criterion.

For each subset the reference intensities, gradients and the Gauss-Newton Hessian
are computed once; every iteration then only samples the current image (B-spline)
at the warped subset and solves a 6x6 (first order) or 12x12 (second order) system.
The first-order warp is updated by exact inverse composition of affine maps. The
second-order warp is updated by composing with the first-order inverse of the
increment and re-projecting the result onto the quadratic basis over the subset,
which converges to the same solution (the increment vanishes there).

Parameter order: first order (u, ux, uy, v, vx, vy); second order
(u, ux, uy, uxx, uxy, uyy, v, vx, vy, vxx, vxy, vyy), with
u(dx, dy) = u + ux dx + uy dy + uxx dx^2 / 2 + uxy dx dy + uyy dy^2 / 2.
"""
from __future__ import annotations

import numba
import numpy as np

from pcstrain.dic.interpolation import FAST as _FAST
from pcstrain.dic.interpolation import sample as _sample


#: Status codes per point.
OK, NOT_CONVERGED, OUT_OF_IMAGE, NO_TEXTURE, SINGULAR, NOT_REACHED = 0, 1, 2, 3, 4, 5
STATUS_TEXT = {OK: "ok", NOT_CONVERGED: "did not converge", OUT_OF_IMAGE: "left the image",
               NO_TEXTURE: "no texture", SINGULAR: "singular system", NOT_REACHED: "not reached"}

#: Subsets whose intensity spread is below this (grey levels RMS) have no usable texture.
MIN_TEXTURE = 0.5


def n_params(order: int) -> int:
    return 6 if order == 1 else 12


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


@numba.njit(cache=True, inline="always")
def _basis(x, y, shape_order, out):
    """Shape-function basis at offset (x, y): (1, x, y) or (1, x, y, x^2/2, xy, y^2/2)."""
    out[0] = 1.0
    out[1] = x
    out[2] = y
    if shape_order == 2:
        out[3] = 0.5 * x * x
        out[4] = x * y
        out[5] = 0.5 * y * y


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def subset_hessians(gx, gy, centres, half, shape_order, L_out, ok_out):
    """Cholesky factor of every subset's Gauss-Newton Hessian; it depends on the reference alone,
    so a reference prepared once serves every current image."""
    n = centres.shape[0]
    nb = 3 if shape_order == 1 else 6
    npar = 2 * nb
    for k in numba.prange(n):
        cx = centres[k, 0]
        cy = centres[k, 1]
        H = np.zeros((npar, npar))
        phi = np.empty(nb)
        jq = np.empty(npar)
        for j in range(-half, half + 1):
            for i in range(-half, half + 1):
                fx = gx[cy + j, cx + i]
                fy = gy[cy + j, cx + i]
                _basis(float(i), float(j), shape_order, phi)
                for a in range(nb):
                    jq[a] = fx * phi[a]
                    jq[nb + a] = fy * phi[a]
                for a in range(npar):
                    for b in range(a + 1):
                        H[a, b] += jq[a] * jq[b]
        ok_out[k] = _cholesky(H, L_out[k])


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


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def icgn(ref, gx, gy, coef, interp_order, centres, chol, chol_ok, p0, half, shape_order, max_iter, tol, projector,
         zncc_floor, p_out, zncc_out, iter_out, status_out):
    """Solve every subset in ``centres`` (n, 2) integer (x, y), starting from ``p0``.

    ``chol``, ``chol_ok``: the subsets' Hessian factors from :func:`subset_hessians`.
    A subset still correlating below ``zncc_floor`` after a few iterations is given up.
    """
    n = centres.shape[0]
    side = 2 * half + 1
    m = side * side
    nb = 3 if shape_order == 1 else 6
    npar = 2 * nb
    dxs = np.empty(m)
    dys = np.empty(m)
    idx = 0
    for j in range(-half, half + 1):
        for i in range(-half, half + 1):
            dxs[idx] = i
            dys[idx] = j
            idx += 1
    for k in numba.prange(n):
        cx = centres[k, 0]
        cy = centres[k, 1]
        f = np.empty(m)
        g = np.empty(m)
        wx = np.empty(6)
        wy = np.empty(6)
        phi = np.empty(nb)
        # Reference subset and its zero-mean form.
        fsum = 0.0
        for q in range(m):
            f[q] = ref[cy + int(dys[q]), cx + int(dxs[q])]
            fsum += f[q]
        fm = fsum / m
        ss = 0.0
        for q in range(m):
            f[q] -= fm
            ss += f[q] * f[q]
        df = np.sqrt(ss)
        p = p0[k].copy()
        if df < MIN_TEXTURE * np.sqrt(m):
            p_out[k] = p
            zncc_out[k] = np.nan
            iter_out[k] = 0
            status_out[k] = NO_TEXTURE
            continue
        if not chol_ok[k]:
            p_out[k] = p
            zncc_out[k] = np.nan
            iter_out[k] = 0
            status_out[k] = SINGULAR
            continue
        L = chol[k]
        # Steepest-descent images: gradient times basis, per pixel of the subset.
        J = np.empty((m, npar))
        for q in range(m):
            fx = gx[cy + int(dys[q]), cx + int(dxs[q])]
            fy = gy[cy + int(dys[q]), cx + int(dxs[q])]
            _basis(dxs[q], dys[q], shape_order, phi)
            for a in range(nb):
                J[q, a] = fx * phi[a]
                J[q, nb + a] = fy * phi[a]
        bvec = np.empty(npar)
        zbuf = np.empty(npar)
        X = np.empty((3, 3))
        Y = np.empty((3, 3))
        XX = np.empty((5, 5))
        XY = np.empty((5, 5))
        YY = np.empty((5, 5))
        V = np.empty((5, 5))
        dp = np.zeros(npar)
        status = NOT_CONVERGED
        it = 0
        zn = np.nan
        for it in range(1, max_iter + 1):
            # Sample the current image on the warped subset.
            gs = 0.0
            bad = False
            for q in range(m):
                x = dxs[q]
                y = dys[q]
                if shape_order == 1:
                    wxp = cx + x + p[0] + p[1] * x + p[2] * y
                    wyp = cy + y + p[3] + p[4] * x + p[5] * y
                else:
                    wxp = cx + x + p[0] + p[1] * x + p[2] * y + 0.5 * p[3] * x * x + p[4] * x * y + 0.5 * p[5] * y * y
                    wyp = cy + y + p[6] + p[7] * x + p[8] * y + 0.5 * p[9] * x * x + p[10] * x * y + 0.5 * p[11] * y * y
                v = _sample(coef, interp_order, wxp, wyp, wx, wy)
                if np.isnan(v):
                    bad = True
                    break
                g[q] = v
                gs += v
            if bad:
                status = OUT_OF_IMAGE
                break
            gm = gs / m
            ss = 0.0
            for q in range(m):
                g[q] -= gm
                ss += g[q] * g[q]
            dg = np.sqrt(ss)
            if dg < 1e-12:
                status = NO_TEXTURE
                break
            ratio = df / dg
            for a in range(npar):
                bvec[a] = 0.0
            znssd = 0.0
            for q in range(m):
                r = f[q] - ratio * g[q]
                znssd += (r / df) * (r / df)
                for a in range(npar):
                    bvec[a] += J[q, a] * r
            zn = 1.0 - 0.5 * znssd
            if it > 10 and zn < zncc_floor:
                break  # hopeless: not converging towards a match, stop spending iterations
            _cho_solve(L, bvec, zbuf, dp)
            # dp = -H^-1 J^T (f - ratio g) minimises ||f(W(dp)) - ratio g||; the warp
            # then moves by the inverse of that increment.
            for a in range(npar):
                dp[a] = -dp[a]
            if shape_order == 1:
                # Affine: W(p) <- W(p) o W(dp)^-1, both as 3x3 matrices.
                a11 = 1.0 + dp[1]
                a12 = dp[2]
                a13 = dp[0]
                a21 = dp[4]
                a22 = 1.0 + dp[5]
                a23 = dp[3]
                det = a11 * a22 - a12 * a21
                if abs(det) < 1e-12:
                    status = SINGULAR
                    break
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
            if np.sqrt(step) < tol:
                status = OK
                break
        p_out[k] = p
        zncc_out[k] = zn
        iter_out[k] = it
        status_out[k] = status
