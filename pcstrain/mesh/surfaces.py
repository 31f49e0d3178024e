"""Best-fit plane and circular cylinder, the 2-D parameter domains they give a cloud, and
whether a fitted model suits the points at all (judged against the points' own noise)."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pcstrain.errors import InputError

log = logging.getLogger(__name__)

#: A model fits when its RMS residual is within this many times the points' own noise ...
FIT_FACTOR = 5.0
#: ... or within this fraction of its size (cylinder radius, plane span): a real specimen's
#: barrelling or wrinkles are shape, not a wrong model. Beyond half the limit a fit is warned about.
SHAPE_FRACTION = 0.02
#: Noise is never taken below this fraction of the cloud's extent (float round-off of exact data).
NOISE_FLOOR = 1e-7
#: A plane parameterises a surface only while every part of it faces the plane's normal within this.
MAX_PLANE_TILT_DEG = 80.0


@dataclass(frozen=True)
class PlaneFit:
    centroid: np.ndarray
    normal: np.ndarray  # unit, oriented towards the world origin
    rms: float


@dataclass(frozen=True)
class CylinderFit:
    point: np.ndarray  # a point on the axis (the foot of the perpendicular from the cloud's centroid)
    axis: np.ndarray  # unit axis direction (towards +Z where the axis is near Z)
    radius: float
    rms: float


def _finite(points: np.ndarray, need: int, what: str) -> np.ndarray:
    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) < need:
        raise InputError(f"{what}: {len(P)} valid points, need at least {need}")
    return P


def fit_plane(points: np.ndarray, towards: np.ndarray | None = None) -> PlaneFit:
    """Least-squares plane.

    Parameters
    ----------
    points : (N, 3) ndarray
    towards : (3,) ndarray, optional
        The normal faces this point (default: the world origin).

    Returns
    -------
    PlaneFit
    """
    P = _finite(points, 3, "plane fit")
    c = P.mean(axis=0)
    _, s, vt = np.linalg.svd(P - c, full_matrices=False)
    if s[1] < 1e-9 * max(s[0], 1e-300):
        raise InputError("plane fit: the points are collinear")
    n = vt[2]
    target = np.zeros(3) if towards is None else np.asarray(towards, float)
    if np.dot(target - c, n) < 0:
        n = -n
    return PlaneFit(c, n, float(s[2] / np.sqrt(len(P))))


def _orient_axis(a: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a)
    k = int(np.argmax(np.abs(a)))
    # Point to +Z when the axis is near Z (the contract), else to the positive dominant axis.
    return -a if a[2] < 0 or (k != 2 and a[k] < 0 and abs(a[2]) < 1e-12) else a


def _circle_fit(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) circle fit: centre and radius."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = np.sum(xy ** 2, axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = sol[:2]
    return centre, float(np.sqrt(sol[2] + centre @ centre))


def _basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def fit_cylinder(points: np.ndarray, axis_guess: np.ndarray | None = None) -> CylinderFit:
    """Least-squares circular cylinder (orthogonal distances).

    The starting axis is ``axis_guess`` or, if none, the cloud's best direction from
    point-pair geometry: surface normals of a cylinder are all perpendicular to its
    axis, so the axis is the direction least represented in local plane normals.

    Parameters
    ----------
    points : (N, 3) ndarray
        mm; at least 6 finite points.
    axis_guess : (3,) ndarray, optional

    Returns
    -------
    CylinderFit
        Axis point and direction, radius (mm) and RMS residual.
    """
    P = _finite(points, 6, "cylinder fit")
    c = P.mean(axis=0)
    if axis_guess is None:
        axis0 = _axis_from_normals(P)
    else:
        axis0 = np.asarray(axis_guess, float) / np.linalg.norm(axis_guess)
    e1, e2 = _basis(axis0)
    centre, r = _circle_fit(np.column_stack([(P - c) @ e1, (P - c) @ e2]))
    p0 = c + centre[0] * e1 + centre[1] * e2

    def residual(q):
        tilt = q[0] * e1 + q[1] * e2
        a = axis0 + tilt
        a /= np.linalg.norm(a)
        foot = p0 + q[2] * e1 + q[3] * e2
        d = P - foot
        return np.linalg.norm(d - np.outer(d @ a, a), axis=1) - q[4]

    sol = least_squares(residual, [0, 0, 0, 0, r], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    q = sol.x
    a = _orient_axis(axis0 + q[0] * e1 + q[1] * e2)
    foot = p0 + q[2] * e1 + q[3] * e2
    foot = foot + a * np.dot(c - foot, a)
    return CylinderFit(foot, a, float(abs(q[4])), float(np.sqrt(np.mean(sol.fun ** 2))))


def _axis_from_normals(P: np.ndarray, k: int = 12) -> np.ndarray:
    from scipy.spatial import cKDTree

    k = min(k, len(P))
    _, nn = cKDTree(P).query(P, k=k)
    nbh = P[nn] - P[nn].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbh, nbh)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    _, v = np.linalg.eigh(normals.T @ normals)
    return _orient_axis(v[:, 0])


def unroll(points: np.ndarray, cyl: CylinderFit) -> np.ndarray:
    """Cylinder parameter domain: arc length r*theta (counter-clockwise about the axis) and axial z.

    Parameters
    ----------
    points : (N, 3) ndarray
    cyl : CylinderFit

    Returns
    -------
    (N, 2) ndarray
        mm.
    """
    e1, e2 = _basis(cyl.axis)
    d = np.asarray(points, float) - cyl.point
    theta = np.arctan2(d @ e2, d @ e1)
    # Cut the circle in the middle of the widest gap between the points, so no view is split by the seam:
    # a partial arc stays whole (centred on 0), and so does each side of a 360-degree rig's cloud, whose
    # mean direction (where the cut used to go, opposite) is anywhere.
    t = np.sort(theta[np.isfinite(theta)])
    if len(t):
        gaps = np.diff(np.append(t, t[0] + 2 * np.pi))
        k = int(np.argmax(gaps))
        theta = np.angle(np.exp(1j * (theta - (t[k] + 0.5 * gaps[k] + np.pi))))
    return np.column_stack([cyl.radius * theta, d @ cyl.axis])


def plane_coords(points: np.ndarray, plane: PlaneFit) -> np.ndarray:
    """Plane parameter domain: coordinates along world X and n x X projected into the plane.

    Parameters
    ----------
    points : (N, 3) ndarray
    plane : PlaneFit

    Returns
    -------
    (N, 2) ndarray
        mm.
    """
    x, y = plane_axes(plane.normal)
    d = np.asarray(points, float) - plane.centroid
    return np.column_stack([d @ x, d @ y])


def plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane axes for a unit normal n: x = world X projected (world Y if X is near n), y = n x x."""
    n = np.asarray(normal, float)
    ex = np.array([1.0, 0, 0])
    if abs(n @ ex) > 0.99:
        ex = np.array([0, 1.0, 0])
    x = ex - (ex @ n) * n
    x /= np.linalg.norm(x)
    return x, np.cross(n, x)


def local_geometry(points: np.ndarray, k: int = 20) -> tuple[float, np.ndarray]:
    """The points' own noise and normals, from a local quadric fitted to each point's ``k`` neighbours.

    The quadric takes up the surface's curvature, so what is left is scatter; each
    neighbourhood's residual variance is corrected for the six fitted coefficients and
    the median over neighbourhoods taken.

    Parameters
    ----------
    points : (N, 3) array
        Finite points.
    k : int
        Neighbours per point (at least 8).

    Returns
    -------
    noise : float
        RMS scatter about a smooth surface, mm.
    normals : (N, 3) ndarray
        Unit local normals (unoriented).
    """
    from scipy.spatial import cKDTree

    P = np.asarray(points, float)
    k = min(k, len(P))
    if k < 8:
        raise InputError(f"surface fit: {len(P)} points, too few to tell noise from shape (need 8)")
    _, nn = cKDTree(P).query(P, k=k)
    nbh = P[nn] - P[nn].mean(axis=1, keepdims=True)
    axes = np.linalg.eigh(np.einsum("nki,nkj->nij", nbh, nbh))[1]  # columns: normal, then tangents
    local = np.einsum("nki,nij->nkj", nbh, axes)
    w, u, v = local[..., 0], local[..., 2], local[..., 1]
    A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
    AtA = np.einsum("nki,nkj->nij", A, A) + 1e-12 * np.eye(6)
    coef = np.linalg.solve(AtA, np.einsum("nki,nk->ni", A, w)[..., None])[..., 0]
    res = w - np.einsum("nki,ni->nk", A, coef)
    var = np.sum(res ** 2, axis=1) / max(k - 6, 1)
    return float(np.sqrt(np.median(var))), axes[:, :, 0]


def _limit(noise: float, size: float, P: np.ndarray) -> tuple[float, float]:
    extent = float(np.linalg.norm(np.ptp(P, axis=0)))
    noise = max(noise, NOISE_FLOOR * extent)
    return noise, max(FIT_FACTOR * noise, SHAPE_FRACTION * size)


def check_cylinder(points: np.ndarray, cyl: CylinderFit) -> None:
    """Refuse a cylinder that does not describe the points; warn near the limit.

    Parameters
    ----------
    points : (N, 3) array
        The points the cylinder was fitted to.
    cyl : CylinderFit

    Raises
    ------
    InputError
        When the residual exceeds :data:`FIT_FACTOR` times the points' noise and
        :data:`SHAPE_FRACTION` of the radius, or when a plane fits the points within
        their noise (a flat patch leaves a cylinder's axis and radius undetermined).
    """
    P = _finite(points, 8, "cylinder fit")
    noise, _ = local_geometry(P)
    noise, limit = _limit(noise, cyl.radius, P)
    what = (f"cylinder fit: residual RMS {cyl.rms:.3g} mm (radius {cyl.radius:.4g} mm) against the points' own noise "
            f"{noise:.3g} mm")
    if cyl.rms > limit:
        raise InputError(f"{what}: the points are not a cylinder (limit {limit:.3g} mm); use `surface` plane or check "
                         "the points")
    flat = fit_plane(P)
    if flat.rms <= FIT_FACTOR * noise:
        raise InputError(f"cylinder fit: a plane fits the points within their noise (plane residual RMS {flat.rms:.3g} "
                         f"mm, noise {noise:.3g} mm), so no cylinder axis or radius is determined; use `surface` plane")
    if cyl.rms > 0.5 * limit:
        log.warning("%s: near the limit %.3g mm of a cylinder that suits them", what, limit)


def check_plane(points: np.ndarray, plane: PlaneFit) -> None:
    """Refuse a plane that cannot parameterise the points; warn when they are far from flat.

    Strains are measured in each triangle's own plane, so a curved surface is measured
    right as long as the best-fit plane maps it one to one; a surface that turns edge-on
    to the plane (a tube seen all round) folds in it and is refused.

    Parameters
    ----------
    points : (N, 3) array
    plane : PlaneFit

    Raises
    ------
    InputError
        When part of the surface turns more than :data:`MAX_PLANE_TILT_DEG` from the plane's normal.
    """
    P = _finite(points, 3, "plane fit")
    if len(P) < 8:  # too few to tell noise from shape; a handful of points cannot fold either
        return
    noise, normals = local_geometry(P)
    span = float(np.linalg.norm(np.ptp(plane_coords(P, plane), axis=0)))
    noise, limit = _limit(noise, span, P)
    what = f"plane fit: residual RMS {plane.rms:.3g} mm against the points' own noise {noise:.3g} mm"
    tilt = np.degrees(np.arccos(np.clip(np.abs(normals @ plane.normal), 0, 1)))
    edge_on = float(np.mean(tilt > MAX_PLANE_TILT_DEG))
    if edge_on > 0.01:
        raise InputError(f"{what}, and {100 * edge_on:.0f} % of the surface turns more than {MAX_PLANE_TILT_DEG:.0f} "
                         "degrees from the plane: it folds in the plane's coordinates; use `surface` cylinder")
    if plane.rms > limit:
        log.warning("%s (limit %.3g mm): the surface is curved; strains are still measured in each triangle's plane, "
                    "but check whether `surface` cylinder suits it", what, limit)
