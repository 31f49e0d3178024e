"""A zone's radial and axial strain from one least-squares fit of its whole displacement field.

The zone's fixed material set, frame 0 positions X, is fitted in every frame by a rigid
motion of an axisymmetric stretch about frame 0's axis:

    x = R (X + e_r(h) rho r_hat + u_z(h) z_hat) + t

with h the height along the axis, rho r_hat the point's radius vector, e_r(h) and u_z(h)
quadratic in h. The rigid motion (R, t: 6 degrees of freedom) takes up any shift or tilt
of the specimen, so a shift towards the cameras is no expansion; what separates the two
on the ~70 degree arc one camera pair sees is the circumferential displacement, as for
the hoop strain, but here every point of the zone enters, not chiefly the zone's side
edges (where a mean of CST strains telescopes to). On the ray-traced cell this gives
2-3 times less noise than the mean of the point strains.

The zone's radial strain is e_r(h) averaged over its points; its axial strain is the
change of the distance along the axis between the zone's end rings,
(u_z(h_top) - u_z(h_bottom)) / (h_top - h_bottom): the gauge as a pair of LVDTs on the
end rings would read it, from every point of the zone. Both are stretch strains of the
model; :func:`zone_fit` converts them to the field's measure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pcstrain.errors import InputError
from pcstrain.mesh.surfaces import CylinderFit

#: Gauss-Newton passes for the rigid motion (rotations of a loaded specimen are small: two suffice).
PASSES = 4
#: Fewest points a zone fit takes (12 unknowns).
MIN_POINTS = 24


@dataclass
class ZoneFit:
    """Per frame (F,): the fitted zone-mean radial strain, axial gauge strain (stretch measure) and
    the RMS of the fit's residual (mm): the points' noise where the model holds."""

    radial: np.ndarray
    axial: np.ndarray
    rms_mm: np.ndarray


def _design(X: np.ndarray, c: np.ndarray, axis: np.ndarray, rho_hat: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """(N, 3, 12): columns translation (3), rotation about c (3), e_r coefficients (3), u_z coefficients (3)."""
    n = len(X)
    eye = np.eye(3)
    cols = [np.broadcast_to(eye[k], (n, 3)) for k in range(3)]
    cols += [np.cross(eye[k], X - c) for k in range(3)]
    cols += [rho_hat * (xi ** q)[:, None] for q in range(3)]
    cols += [np.outer(xi ** q, axis) for q in range(3)]
    return np.stack(cols, axis=-1)


def fit_zone(positions: np.ndarray, members: np.ndarray, cyl: CylinderFit) -> ZoneFit:
    """Fit every frame of one zone's fixed material set (see the module notes).

    Parameters
    ----------
    positions : (F, N, 3) mm; the members must be finite in every frame that is fitted
        (a frame with a lost member gives NaN)
    members : (N,) bool, the zone's fixed material set
    cyl : frame 0's cylinder (its axis)

    Returns
    -------
    ZoneFit, stretch strains (frame 0: zero).

    Raises
    ------
    InputError
        If the zone has fewer than :data:`MIN_POINTS` members or no height.
    """
    P = np.asarray(positions, float)[:, members]
    if len(P[0]) < MIN_POINTS:
        raise InputError(f"zone fit: {len(P[0])} points, need at least {MIN_POINTS}")
    X = P[0]
    d = X - cyl.point
    h = d @ cyl.axis
    radial = d - np.outer(h, cyl.axis)
    lo, hi = h.min(), h.max()
    if not hi > lo:
        raise InputError("zone fit: the zone's points have no height along the axis")
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    xi = (h - mid) / half  # -1 at the bottom ring, +1 at the top
    c = X.mean(axis=0)
    A = _design(X, c, cyl.axis, radial, xi).reshape(-1, 12)  # e_r multiplies rho r_hat: a stretch
    pinv = np.linalg.pinv(A)
    F = len(P)
    out = ZoneFit(np.full(F, np.nan), np.full(F, np.nan), np.full(F, np.nan))
    for f in range(F):
        x = P[f]
        if not np.all(np.isfinite(x)):
            continue
        R, t = np.eye(3), np.zeros(3)
        for _ in range(PASSES):
            y = (x - t) @ R  # R^T (x - t): pulled back by the rigid motion so far
            sol = pinv @ (y - X).ravel()
            step = Rotation.from_rotvec(sol[3:6]).as_matrix()
            t = t + R @ (c + sol[:3] - step @ c)
            R = R @ step
        resid = (y - X).ravel() - A @ sol
        er, uz = sol[6:9], sol[9:12]
        out.radial[f] = er[0] + er[1] * xi.mean() + er[2] * (xi ** 2).mean()
        out.axial[f] = uz[1] / half  # (u_z(top) - u_z(bottom)) / (h_top - h_bottom)
        out.rms_mm[f] = float(np.sqrt(np.mean(np.sum(resid.reshape(-1, 3) ** 2, axis=1))))
    return out
