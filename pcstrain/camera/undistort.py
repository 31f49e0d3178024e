"""The numba kernel behind :func:`pcstrain.camera.model.undistort_normalized` (Newton's method,
analytic Jacobian), in its own module so that cameras without distortion never load numba."""
import numba
import numpy as np

#: Normalised-coordinate tolerance of the iteration; at focal lengths up to 10^4 px this
#: is well below 1e-6 px.
TOL = 1e-12
MAX_ITER = 50


@numba.njit(parallel=True, cache=True)
def undistort_kernel(xd: np.ndarray, dist: np.ndarray) -> np.ndarray:
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    out = np.empty_like(xd)
    for i in numba.prange(xd.shape[0]):
        tx, ty = xd[i, 0], xd[i, 1]
        u, v = tx, ty
        ok = False
        for _ in range(MAX_ITER):
            r2 = u * u + v * v
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)
            fx = u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u * u) - tx
            fy = v * radial + p1 * (r2 + 2 * v * v) + 2 * p2 * u * v - ty
            j11 = radial + 2 * u * u * dradial + 2 * p1 * v + 6 * p2 * u
            j12 = 2 * u * v * dradial + 2 * p1 * u + 2 * p2 * v
            j22 = radial + 2 * v * v * dradial + 6 * p1 * v + 2 * p2 * u
            det = j11 * j22 - j12 * j12
            du = (j22 * fx - j12 * fy) / det
            dv = (j11 * fy - j12 * fx) / det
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
