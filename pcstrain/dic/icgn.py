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
    """Least-squares projector (6, n) onto (1, dx, dy, dx^2/2, dx dy, dy^2/2) over a subset."""
    d = np.arange(-half, half + 1, dtype=float)
    dy, dx = np.meshgrid(d, d, indexing="ij")
    B = np.column_stack([np.ones(dx.size), dx.ravel(), dy.ravel(), 0.5 * dx.ravel() ** 2,
                         (dx * dy).ravel(), 0.5 * dy.ravel() ** 2])
    return np.ascontiguousarray(np.linalg.pinv(B))


@numba.njit(cache=True)
def _solve(H, b, out):
    """Solve H out = b by Cholesky (H symmetric positive definite); False if it is not."""
    n = H.shape[0]
    L = np.zeros((n, n))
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
    z = np.empty(n)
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
    return True


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def icgn(ref, gx, gy, coef, interp_order, centres, p0, half, shape_order, max_iter, tol, projector, zncc_floor,
         p_out, zncc_out, iter_out, status_out):
    """Solve every subset in ``centres`` (n, 2) integer (x, y), starting from ``p0``.

    A subset still correlating below ``zncc_floor`` after a few iterations is given up.
    """
    n = centres.shape[0]
    side = 2 * half + 1
    m = side * side
    npar = 6 if shape_order == 1 else 12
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
        J = np.empty((m, npar))
        g = np.empty(m)
        wx = np.empty(6)
        wy = np.empty(6)
        # Reference subset, its zero-mean form and the steepest-descent images.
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
        for q in range(m):
            fx = gx[cy + int(dys[q]), cx + int(dxs[q])]
            fy = gy[cy + int(dys[q]), cx + int(dxs[q])]
            x = dxs[q]
            y = dys[q]
            if shape_order == 1:
                J[q, 0] = fx
                J[q, 1] = fx * x
                J[q, 2] = fx * y
                J[q, 3] = fy
                J[q, 4] = fy * x
                J[q, 5] = fy * y
            else:
                J[q, 0] = fx
                J[q, 1] = fx * x
                J[q, 2] = fx * y
                J[q, 3] = fx * 0.5 * x * x
                J[q, 4] = fx * x * y
                J[q, 5] = fx * 0.5 * y * y
                J[q, 6] = fy
                J[q, 7] = fy * x
                J[q, 8] = fy * y
                J[q, 9] = fy * 0.5 * x * x
                J[q, 10] = fy * x * y
                J[q, 11] = fy * 0.5 * y * y
        H = np.zeros((npar, npar))
        for q in range(m):
            for a in range(npar):
                ja = J[q, a]
                for b in range(a + 1):
                    H[a, b] += ja * J[q, b]
        for a in range(npar):
            for b in range(a):
                H[b, a] = H[a, b]
        bvec = np.empty(npar)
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
            if not _solve(H, bvec, dp):
                status = SINGULAR
                break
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
                # W_new(x) = W(p)(x - d(x)), d the increment's displacement; refit the quadratic.
                for c in range(2):
                    o = 6 * c
                    acc = np.zeros(6)
                    for q in range(m):
                        x = dxs[q]
                        y = dys[q]
                        ddx = dp[0] + dp[1] * x + dp[2] * y + 0.5 * dp[3] * x * x + dp[4] * x * y + 0.5 * dp[5] * y * y
                        ddy = dp[6] + dp[7] * x + dp[8] * y + 0.5 * dp[9] * x * x + dp[10] * x * y + 0.5 * dp[11] * y * y
                        xs = x - ddx
                        ys = y - ddy
                        val = (p[o] + p[o + 1] * xs + p[o + 2] * ys + 0.5 * p[o + 3] * xs * xs + p[o + 4] * xs * ys
                               + 0.5 * p[o + 5] * ys * ys)
                        val -= ddx if c == 0 else ddy
                        for a in range(6):
                            acc[a] += projector[a, q] * val
                    for a in range(6):
                        p[o + a] = acc[a]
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
