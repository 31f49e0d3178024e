"""The numba kernels behind :func:`pcstrain.camera.model.distort_normalized` and
:func:`~pcstrain.camera.model.undistort_normalized` (every lens model; Newton's method with the
analytic Jacobian), in their own module so that commands that never project load no numba."""
import numba
import numpy as np

#: Normalised-coordinate tolerance of the undistortion iteration; at focal lengths up to
#: 10^4 px this is well below 1e-6 px.
TOL = 1e-12
MAX_ITER = 50
FISHEYE = 2  # model code; standard and rational both run the rational branch (code 0)


@numba.njit(cache=True, inline="always")
def _distort_point(x, y, code, d):
    """Distorted (xd, yd) of one normalised point and the Jacobian d(xd, yd)/d(x, y)."""
    r2 = x * x + y * y
    if code == FISHEYE:
        r = np.sqrt(r2)
        if r < 1e-12:
            return x, y, 1.0, 0.0, 0.0, 1.0
        th = np.arctan(r)
        t2 = th * th
        poly = 1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3])))
        dpoly = 1 + t2 * (3 * d[0] + t2 * (5 * d[1] + t2 * (7 * d[2] + t2 * 9 * d[3])))  # d(th*poly)/dth
        s = th * poly / r
        ds_dr = (dpoly / (1 + r2) - s) / r
        return (s * x, s * y, s + ds_dr * x * x / r, ds_dr * x * y / r,
                ds_dr * x * y / r, s + ds_dr * y * y / r)
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11]
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    radial = num / den
    drad = (dnum * den - num * dden) / (den * den)  # d radial / d r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r2 * r2
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r2 * r2
    px = s1 + 2 * s2 * r2  # d(prism_x)/d r2
    py = s3 + 2 * s4 * r2
    j11 = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x + 2 * x * px
    j12 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y + 2 * y * px
    j21 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y + 2 * x * py
    j22 = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x + 2 * y * py
    return xd, yd, j11, j12, j21, j22


@numba.njit(parallel=True, cache=True)
def distort_kernel(xn, code, d):
    out = np.empty_like(xn)
    for i in numba.prange(xn.shape[0]):
        xd, yd, j11, j12, j21, j22 = _distort_point(xn[i, 0], xn[i, 1], code, d)
        # Beyond a fold the point has a twin nearer the centre: it is not imaged here.
        if not j11 * j22 - j12 * j21 > 0:
            xd = np.nan
            yd = np.nan
        out[i, 0] = xd
        out[i, 1] = yd
    return out


@numba.njit(parallel=True, cache=True)
def undistort_kernel(xd, code, d):
    out = np.empty_like(xd)
    for i in numba.prange(xd.shape[0]):
        tx, ty = xd[i, 0], xd[i, 1]
        u, v = tx, ty
        ok = False
        det = 1.0
        for _ in range(MAX_ITER):
            fx, fy, j11, j12, j21, j22 = _distort_point(u, v, code, d)
            fx -= tx
            fy -= ty
            det = j11 * j22 - j12 * j21
            du = (j22 * fx - j12 * fy) / det
            dv = (j11 * fy - j21 * fx) / det
            u -= du
            v -= dv
            if abs(du) < TOL and abs(dv) < TOL:
                ok = True
                break
        # A fold in the model (det <= 0) means this pixel has no undistorted preimage.
        if not ok or det <= 0 or not np.isfinite(u):
            u = np.nan
            v = np.nan
        out[i, 0] = u
        out[i, 1] = v
    return out
