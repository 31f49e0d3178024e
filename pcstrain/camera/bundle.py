"""Bundle adjustment of a camera rig from board views: one least-squares problem.

Unknowns: every camera's intrinsics (fx, fy, cx, cy and the distortion coefficients of
the rig's lens model, :func:`intrinsic_names`), every camera's pose relative to the
reference (first) camera, and every board view's pose in the reference camera's frame.
A view need not be seen by every camera, so rigs whose cameras never all see the board
at once (front and rear pairs around a cell) are solved jointly as long as the views
chain them together. The Jacobian is sparse (a residual depends on one camera and one
view) and computed by grouped finite differences; its value at the solution gives each
parameter's standard deviation.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.spatial.transform import Rotation

from pcstrain.camera.model import Camera, distort_normalized

#: Distortion coefficients of each lens model, in OpenCV's (and calibration.json's) order.
_DIST_NAMES = {"standard": ("k1", "k2", "p1", "p2", "k3"),
               "rational": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"),
               "fisheye": ("k1", "k2", "k3", "k4")}


def intrinsic_names(model: str = "standard") -> tuple[str, ...]:
    """Intrinsic parameters per camera of a lens model, in the bundle's order.

    Parameters
    ----------
    model : str
        Lens model (:data:`pcstrain.camera.model.LENS_MODELS`).

    Returns
    -------
    tuple of str
        ``fx, fy, cx, cy`` then the model's distortion coefficients.
    """
    return ("fx", "fy", "cx", "cy") + _DIST_NAMES[model]


@dataclass
class Observations:
    """Board targets seen by the cameras, one row per target per camera and view.

    ``camera`` and ``view`` are integer indices; ``X`` are board coordinates (mm),
    ``uv`` the measured pixels.
    """

    camera: np.ndarray
    view: np.ndarray
    X: np.ndarray
    uv: np.ndarray

    def __post_init__(self) -> None:
        order = np.argsort(self.camera, kind="stable")
        self.camera = np.asarray(self.camera, int)[order]
        self.view = np.asarray(self.view, int)[order]
        self.X = np.asarray(self.X, float)[order]
        self.uv = np.asarray(self.uv, float)[order]

    def __len__(self) -> int:
        return len(self.camera)


@dataclass
class Solution:
    """A solved rig: cameras (the reference at the identity), view poses, residuals and the covariance
    of the free rig parameters (intrinsics and camera poses, in parameter order; not the view poses)."""

    cameras: list[Camera]
    view_poses: dict[int, tuple[np.ndarray, np.ndarray]]
    residuals: np.ndarray
    covariance: np.ndarray
    free: np.ndarray
    n_cameras: int

    def rms(self, mask: np.ndarray | None = None) -> float:
        r = self.residuals if mask is None else self.residuals[mask]
        return float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))) if len(r) else float("nan")


def _pose(rvec: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return Rotation.from_rotvec(rvec).as_matrix(), np.asarray(t, float)


class _Problem:
    def __init__(self, obs: Observations, n_cams: int, views: np.ndarray, free: np.ndarray, model: str = "standard"):
        self.obs = obs
        self.model = model
        self.ni = len(intrinsic_names(model))
        self.n_cams = n_cams
        self.views = views  # view ids, in parameter order
        self.view_index = {int(v): k for k, v in enumerate(views)}
        self.vk = np.array([self.view_index[int(v)] for v in obs.view], int)
        self.slices = [np.flatnonzero(obs.camera == c) for c in range(n_cams)]
        self.slices = [slice(s[0], s[-1] + 1) if len(s) else slice(0, 0) for s in self.slices]
        self.free = free
        self.n_params = self.ni * n_cams + 6 * (n_cams - 1) + 6 * len(views)

    def unpack(self, p: np.ndarray):
        nc, ni = self.n_cams, self.ni
        intr = p[:ni * nc].reshape(nc, ni)
        cam = np.vstack([np.zeros(6), p[ni * nc:ni * nc + 6 * (nc - 1)].reshape(nc - 1, 6)])
        view = p[ni * nc + 6 * (nc - 1):].reshape(-1, 6)
        return intr, cam, view

    def project(self, p: np.ndarray) -> np.ndarray:
        intr, cam, view = self.unpack(p)
        o = self.obs
        Rv = Rotation.from_rotvec(view[:, :3]).as_matrix()
        Xr = np.einsum("pij,pj->pi", Rv[self.vk], o.X) + view[self.vk, 3:]
        out = np.empty((len(o), 2))
        for c, sl in enumerate(self.slices):
            if sl.stop == sl.start:
                continue
            Rc = Rotation.from_rotvec(cam[c, :3]).as_matrix()
            Xc = Xr[sl] @ Rc.T + cam[c, 3:]
            xd = distort_normalized(Xc[:, :2] / Xc[:, 2:3], intr[c, 4:], self.model)
            out[sl, 0] = intr[c, 0] * xd[:, 0] + intr[c, 2]
            out[sl, 1] = intr[c, 1] * xd[:, 1] + intr[c, 3]
        return out

    def groups(self) -> np.ndarray:
        """Each parameter's finite-difference group: parameters of one kind in different cameras
        (or views) touch disjoint residuals, so one evaluation perturbs them all."""
        nc, ni = self.n_cams, self.ni
        return np.concatenate([np.tile(np.arange(ni), nc), ni + np.tile(np.arange(6), nc - 1),
                               ni + 6 + np.tile(np.arange(6), len(self.views))])

    def sparsity(self) -> coo_matrix:
        o = self.obs
        rows, cols = [], []
        r = np.arange(len(o))
        nc, ni = self.n_cams, self.ni
        for k in range(ni):
            rows.append(r)
            cols.append(o.camera * ni + k)
        moving = o.camera > 0
        for k in range(6):
            rows.append(r[moving])
            cols.append(ni * nc + (o.camera[moving] - 1) * 6 + k)
            rows.append(r)
            cols.append(ni * nc + 6 * (nc - 1) + self.vk * 6 + k)
        rows = np.concatenate(rows)
        cols = np.concatenate(cols)
        rows = np.concatenate([2 * rows, 2 * rows + 1])
        cols = np.concatenate([cols, cols])
        return coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * len(o), self.n_params))


def adjust(obs: Observations, cameras: list[Camera], view_poses: dict[int, tuple[np.ndarray, np.ndarray]],
           fix: tuple[str, ...] = ()) -> Solution:
    """Refine all cameras and view poses together.

    Parameters
    ----------
    obs : Observations
        Every camera's measured targets.
    cameras : list of Camera
        Starting values; ``cameras[0]`` is the reference (its R, t are held at the identity),
        the others' R, t are relative to it. All share one lens model, whose distortion
        coefficients are refined.
    view_poses : dict
        Starting board-to-reference-camera (R, t) of every view index in ``obs``.
    fix : tuple of str
        Intrinsic names (:func:`intrinsic_names` of the lens model) held at their starting
        values in every camera.

    Returns
    -------
    Solution
        With the covariance of the free rig parameters from the Jacobian at the solution.

    Raises
    ------
    ValueError
        When the cameras' lens models differ, or ``fix`` names a parameter the model lacks.
    """
    nc = len(cameras)
    model = cameras[0].model
    if any(c.model != model for c in cameras):
        raise ValueError(f"`cameras` mix lens models {sorted({c.model for c in cameras})}; the bundle takes one")
    names = intrinsic_names(model)
    ni = len(names)
    views = np.array(sorted(view_poses), int)
    p0 = []
    for c in cameras:
        p0.append([c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2], *c.dist])
    p0 = [np.ravel(p0)]
    for c in cameras[1:]:
        p0.append(np.concatenate([Rotation.from_matrix(c.R).as_rotvec(), c.t]))
    for v in views:
        R, t = view_poses[int(v)]
        p0.append(np.concatenate([Rotation.from_matrix(R).as_rotvec(), t]))
    p0 = np.concatenate(p0)
    free = np.ones(len(p0), bool)
    for name in fix:
        if name not in names:
            raise ValueError(f"`fix`: {name!r} is not an intrinsic of the {model} lens model")
        free[names.index(name):ni * nc:ni] = False
    prob = _Problem(obs, nc, views, free, model)
    full = p0.copy()

    def fun(q):
        full[free] = q
        return (prob.project(full) - obs.uv).ravel()

    pattern = prob.sparsity()
    on = free[pattern.col]
    rows, cols = pattern.row[on], (np.cumsum(free) - 1)[pattern.col[on]]
    groups = prob.groups()[free]

    def jac(q, f0):
        return _grouped_differences(fun, q, f0, rows, cols, groups)

    n_rig = int(free[:ni * nc + 6 * (nc - 1)].sum())  # free intrinsics and camera poses; view poses follow
    # The distortion kernel's threads cost more to wake than its few thousand points take.
    with _numba_threads(1):
        x, J, cost = _levenberg_marquardt(fun, jac, p0[free], n_rig)
    full[free] = x
    dof = max(2 * len(obs) - int(free.sum()), 1)
    cov = np.linalg.pinv(_schur((J.T @ J).toarray(), n_rig)[0]) * (cost / dof)
    intr, cam, view = prob.unpack(full)
    out_cams = []
    for c in range(nc):
        fx, fy, cx, cy = intr[c, :4]
        R, t = _pose(cam[c, :3], cam[c, 3:])
        out_cams.append(Camera(K=[[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dist=intr[c, 4:], R=R, t=t,
                               image_size=cameras[c].image_size, model=model))
    poses = {int(v): _pose(view[k, :3], view[k, 3:]) for k, v in enumerate(views)}
    residuals = prob.project(full) - obs.uv
    return Solution(out_cams, poses, residuals, cov, free, nc)


def _grouped_differences(fun, x: np.ndarray, f0: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                         groups: np.ndarray) -> csr_matrix:
    """Sparse forward-difference Jacobian at ``x`` (``f0 = fun(x)``) with nonzeros at (rows, cols).

    Columns in one group share no residual, so one evaluation per group gives all of
    their derivatives; the step is sqrt(machine epsilon) relative, as least_squares takes it.
    """
    h = np.sqrt(np.finfo(float).eps) * np.where(x >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(x))
    h = (x + h) - x  # the step actually taken, in floating point
    vals = np.empty(len(rows))
    entry_group = groups[cols]
    for g in np.unique(groups):
        xp = x.copy()
        xp[groups == g] += h[groups == g]
        sel = entry_group == g
        vals[sel] = (fun(xp) - f0)[rows[sel]] / h[cols[sel]]
    return csr_matrix((vals, (rows, cols)), shape=(len(f0), len(x)))


@contextmanager
def _numba_threads(n: int):
    """Run numba's parallel kernels on ``n`` threads inside the block."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(old)


def _schur(A: np.ndarray, n_rig: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Schur complement of the view-pose blocks of normal matrix ``A``.

    The first ``n_rig`` unknowns are the rig's, then 6 per view; views share no
    residual, so their block of ``A`` is block diagonal and inverts 6 x 6 at a time.
    Every matrix left is small: LAPACK never starts its threads, which on a busy
    machine cost a hundred times the arithmetic.

    Returns
    -------
    S : (n_rig, n_rig) ndarray
        ``U - W V^-1 W^T``, the normal matrix of the rig unknowns alone.
    WVi : (n_rig, 6 n_views) ndarray
        ``W V^-1``.
    Vi : (n_views, 6, 6) ndarray
        The inverted view blocks.
    """
    nv = (len(A) - n_rig) // 6
    idx = n_rig + 6 * np.arange(nv)[:, None] + np.arange(6)
    Vi = np.linalg.inv(A[idx[:, :, None], idx[:, None, :]])
    W = A[:n_rig, n_rig:]
    WVi = np.einsum("cvj,vjk->cvk", W.reshape(n_rig, nv, 6), Vi).reshape(n_rig, -1)
    return A[:n_rig, :n_rig] - WVi @ W.T, WVi, Vi


def _solve_normal(A: np.ndarray, g: np.ndarray, n_rig: int) -> np.ndarray:
    """The solution of ``A x = -g`` through :func:`_schur`."""
    S, WVi, Vi = _schur(A, n_rig)
    g_rig, g_view = g[:n_rig], g[n_rig:]
    x_rig = np.linalg.solve(S, WVi @ g_view - g_rig)
    x_view = np.einsum("vjk,vk->vj", Vi, (-g_view - A[n_rig:, :n_rig] @ x_rig).reshape(len(Vi), 6))
    return np.concatenate([x_rig, x_view.ravel()])


def _levenberg_marquardt(fun, jac, x: np.ndarray, n_rig: int, max_iter: int = 100, tol: float = 1e-12):
    """Minimise ||fun(x)||^2 by Levenberg-Marquardt on the normal equations (few unknowns, many residuals);
    ``jac(x, fun(x))`` is the Jacobian; the first ``n_rig`` unknowns are the rig's, then 6 per view.

    Returns the solution, the (sparse) Jacobian there and the sum of squared residuals.
    """
    r = fun(x)
    cost = float(r @ r)
    lam = 1e-4
    J = jac(x, r)
    for _ in range(max_iter):
        A = (J.T @ J).toarray()
        g = J.T @ r
        d = np.diag(A).copy()
        d[d <= 0] = 1.0
        while True:
            step = _solve_normal(A + lam * np.diag(d), g, n_rig)
            r_new = fun(x + step)
            c_new = float(r_new @ r_new)
            if np.isfinite(c_new) and c_new <= cost:
                break
            lam *= 10.0
            if lam > 1e12:
                return x, J, cost
        x, r, gain = x + step, r_new, (cost - c_new) / max(cost, 1e-300)
        cost = c_new
        lam = max(lam / 10.0, 1e-12)
        J = jac(x, r)
        if gain < tol:
            break
    return x, J, cost


def parameter_sigma(sol: Solution) -> list[dict]:
    """Standard deviations in each camera's own keys (K, dist, R, t) and its centre.

    Rotation sigmas are those of the matrix entries, propagated from the rotation
    vector's covariance; the reference camera's pose is exact by definition.
    """
    nc = sol.n_cameras
    ni = len(intrinsic_names(sol.cameras[0].model))
    n_rig = ni * nc + 6 * (nc - 1)
    full_cov = np.zeros((n_rig, n_rig))
    idx = np.flatnonzero(sol.free[:n_rig])
    full_cov[np.ix_(idx, idx)] = sol.covariance
    out = []
    for c, cam in enumerate(sol.cameras):
        s = np.sqrt(np.clip(np.diag(full_cov)[c * ni:(c + 1) * ni], 0, None))
        entry = {"K": [[s[0], 0.0, s[2]], [0.0, s[1], s[3]], [0.0, 0.0, 0.0]], "dist": s[4:].tolist(),
                 "R": np.zeros((3, 3)).tolist(), "t": [0.0, 0.0, 0.0], "center": [0.0, 0.0, 0.0]}
        if c > 0:
            k = ni * nc + 6 * (c - 1)
            C = full_cov[k:k + 6, k:k + 6]
            rvec = Rotation.from_matrix(cam.R).as_rotvec()
            # Jacobians of R (9 entries) and of the centre -R^T t with respect to (rvec, t), numerically.
            h = 1e-7
            JR = np.zeros((9, 6))
            Jc = np.zeros((3, 6))
            for j in range(3):
                d = np.zeros(3)
                d[j] = h
                Rp, Rm = Rotation.from_rotvec(rvec + d).as_matrix(), Rotation.from_rotvec(rvec - d).as_matrix()
                JR[:, j] = (Rp - Rm).ravel() / (2 * h)
                Jc[:, j] = (-Rp.T @ cam.t + Rm.T @ cam.t) / (2 * h)
            Jc[:, 3:] = -cam.R.T
            entry["R"] = np.sqrt(np.clip(np.diag(JR @ C @ JR.T), 0, None)).reshape(3, 3).tolist()
            entry["t"] = np.sqrt(np.clip(np.diag(C[3:, 3:]), 0, None)).tolist()
            entry["center"] = np.sqrt(np.clip(np.diag(Jc @ C @ Jc.T), 0, None)).tolist()
        out.append(entry)
    return out


def border_sigma_px(sol: Solution, samples: int = 64) -> list[float]:
    """Per camera, the largest standard deviation (px, both axes together) of where its fitted lens
    images a fixed ray, over rays through the image's border (corners included), from the
    intrinsics' covariance. Large where the boards did not reach the border and left the
    distortion free there, even when the reprojection RMS is at noise level.

    Parameters
    ----------
    sol : Solution
    samples : int
        Rays per image side.

    Returns
    -------
    list of float
    """
    nc = sol.n_cameras
    ni = len(intrinsic_names(sol.cameras[0].model))
    full_cov = np.zeros((ni * nc, ni * nc))
    idx = np.flatnonzero(sol.free[:ni * nc])  # the free intrinsics lead the covariance's order
    full_cov[np.ix_(idx, idx)] = sol.covariance[:len(idx), :len(idx)]
    out = []
    for c, cam in enumerate(sol.cameras):
        w, h = cam.image_size
        s = np.linspace(0, 1, samples)
        a, b = s * (w - 1), s * (h - 1)
        uv = np.column_stack([np.concatenate([a, a, np.zeros(samples), np.full(samples, w - 1.0)]),
                              np.concatenate([np.zeros(samples), np.full(samples, h - 1.0), b, b])])
        xn = cam.pixels_to_normalized(uv)
        xn = xn[np.all(np.isfinite(xn), axis=1)]
        p0 = np.concatenate([[cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]], cam.dist])

        def image(p):
            xd = distort_normalized(xn, p[4:], cam.model)
            return np.column_stack([p[0] * xd[:, 0] + p[2], p[1] * xd[:, 1] + p[3]]).ravel()

        J = np.empty((2 * len(xn), ni))
        for j in range(ni):
            step = 1e-6 * max(abs(p0[j]), 1e-3)
            dp = np.zeros(ni)
            dp[j] = step
            J[:, j] = (image(p0 + dp) - image(p0 - dp)) / (2 * step)
        C = full_cov[c * ni:(c + 1) * ni, c * ni:(c + 1) * ni]
        var = np.einsum("ij,jk,ik->i", J, C, J).reshape(-1, 2).sum(axis=1)
        # A covariance too ill-conditioned to give a variance at all is unbounded uncertainty.
        out.append(float(np.sqrt(np.max(var, initial=0.0))) if np.all(np.isfinite(var) & (var >= 0)) else np.inf)
    return out
