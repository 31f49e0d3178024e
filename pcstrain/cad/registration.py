"""Registration of a measured cloud to a CAD mesh.

Coarse alignment comes from the user's transform, or from FPFH features matched by
RANSAC (open3d) between the cloud and points sampled on the mesh. The fit is then
refined by point-to-plane Gauss-Newton against the exact closest points on the
mesh triangles (not a sampled copy), optionally robust: Tukey weights with a scale
from the median absolute deviation, so outliers (spatter, background) do not pull.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from pcstrain.cad.meshes import CadMesh
from pcstrain.cad.o3d import open3d
from pcstrain.errors import InputError

log = logging.getLogger(__name__)

#: Tukey's biweight constant (95 % efficiency for Gaussian residuals).
TUKEY_C = 4.685


@dataclass
class Registration:
    """``transform`` (4x4) takes cloud points onto the CAD: p_cad = T @ [p, 1]."""

    transform: np.ndarray
    iterations: int
    converged: bool
    rmse_mm: float
    n_inliers: int
    fitness: float
    warnings: list[str] = field(default_factory=list)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, float) @ self.transform[:3, :3].T + self.transform[:3, 3]


def check_units(cloud: np.ndarray, mesh: CadMesh) -> None:
    """Refuse clouds whose size is a factor ~1000 off the mesh's (metres against millimetres)."""
    ext = float(np.linalg.norm(np.ptp(cloud, axis=0)))
    ratio = ext / max(mesh.extent, 1e-300)
    if 2e-4 < ratio < 5e-3:
        raise InputError(f"cloud spans {ext:.4g} but the mesh {mesh.extent:.4g}: the cloud looks like metres and "
                         "the mesh millimetres; scale the cloud by 1000")
    if 200 < ratio < 5000:
        raise InputError(f"cloud spans {ext:.4g} but the mesh {mesh.extent:.4g}: the mesh looks like metres and "
                         "the cloud millimetres; scale the mesh by 1000")


def global_alignment(cloud: np.ndarray, mesh: CadMesh, voxel: float | None = None, seed: int = 0) -> np.ndarray:
    """Coarse 4x4 transform cloud -> mesh from FPFH features and RANSAC, then point-to-plane ICP."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    voxel = voxel or mesh.extent / 60.0
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(cloud, dtype=np.float64)))
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces))
    o3d.utility.random.seed(seed)
    tgt = m.sample_points_uniformly(number_of_points=max(20000, 4 * len(cloud) // 10))
    feats = []
    for pc in (src, tgt):
        down = pc.voxel_down_sample(voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
        f = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
        feats.append((down, f))
    (s_down, s_f), (t_down, t_f) = feats
    o3d.utility.random.seed(seed)
    ransac = reg.registration_ransac_based_on_feature_matching(
        s_down, t_down, s_f, t_f, True, 1.5 * voxel, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(200000, 0.999))
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    icp = reg.registration_icp(src, tgt, 1.5 * voxel, ransac.transformation, reg.TransformationEstimationPointToPlane(),
                               reg.ICPConvergenceCriteria(max_iteration=60))
    return np.asarray(icp.transformation)


#: Smallest robust scale of the residuals, as a fraction of the part's size.
SCALE_FLOOR = 1e-6
#: Normal-matrix eigenvalues below this fraction of the largest are directions the cloud does not fix.
DEGENERATE = 1e-8


def _constrained_step(N: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Gauss-Newton step in the directions the data constrain; zero along the rest."""
    vals, vecs = np.linalg.eigh(N)
    if not np.all(np.isfinite(vals)) or vals[-1] <= 0:
        raise InputError("ICP: no point of the cloud fits the mesh (check the initial transform)")
    keep = vals > DEGENERATE * vals[-1]
    coef = (vecs[:, keep].T @ b) / vals[keep]
    return vecs[:, keep] @ coef


def refine(cloud: np.ndarray, mesh: CadMesh, init: np.ndarray, robust: bool = True, max_iterations: int = 60,
           tol: float = 1e-7) -> Registration:
    """Point-to-plane Gauss-Newton on exact closest points of the mesh."""
    P = np.asarray(cloud, float)
    T = np.array(init, float)
    c = mesh.centre
    converged = False
    w = np.ones(len(P))
    it = 0
    for it in range(1, max_iterations + 1):
        X = P @ T[:3, :3].T + T[:3, 3]
        _, face = mesh.closest(X)
        n = mesh.face_normals[face]
        # Distance to the closest face's plane, in float64 (the query itself is float32).
        r = np.sum((X - mesh.vertices[mesh.faces[face, 0]]) * n, axis=1)
        if robust:
            # Floored at a precision far below any measurement: a noise-free cloud has a MAD of
            # rounding size, which would otherwise weight every point out.
            scale = max(1.4826 * np.median(np.abs(r - np.median(r))), SCALE_FLOOR * mesh.extent)
            u = r / (TUKEY_C * scale)
            w = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
        # Rotations scaled by the part's size, so all six columns are in mm and comparable.
        A = np.column_stack([np.cross(X - c, n) / mesh.extent, n])
        Aw = A * w[:, None]
        delta = _constrained_step(A.T @ Aw, -Aw.T @ r)
        delta[:3] /= mesh.extent
        Rd = cv2.Rodrigues(delta[:3])[0]
        step = np.eye(4)
        step[:3, :3] = Rd
        step[:3, 3] = delta[3:] + c - Rd @ c  # rotation about the mesh centre
        T = step @ T
        log.debug('ICP %d: %.3g %.3g', it, np.linalg.norm(delta[:3]) * mesh.extent, np.linalg.norm(delta[3:]))
        if np.linalg.norm(delta[:3]) * mesh.extent + np.linalg.norm(delta[3:]) < tol * max(mesh.extent, 1.0):
            converged = True
            break
    X = P @ T[:3, :3].T + T[:3, 3]
    d = mesh.signed_distance(X)
    inliers = w > 0 if robust else np.ones(len(P), bool)
    rmse = float(np.sqrt(np.mean(d[inliers] ** 2)))
    warnings = [] if converged else [f"ICP did not converge in {max_iterations} iterations; check the result"]
    rotations, translations = weak_directions(X[inliers])
    if rotations + translations:
        parts = [f"{n} {what}{'s' if n > 1 else ''}"
                 for n, what in ((rotations, "rotation"), (translations, "translation")) if n]
        warnings.append(f"the cloud leaves {rotations + translations} of 6 degrees of freedom unconstrained "
                        f"({' and '.join(parts)}: a sphere, a surface of revolution or extrusion, or a flat patch): "
                        "the fit along them is arbitrary, kept from the initial transform where the mesh fixes nothing")
    return Registration(T, it, converged, rmse, int(inliers.sum()), float(inliers.mean()), warnings)


#: Information-matrix eigenvalues below this fraction of the largest are degrees of freedom the
#: cloud's shape does not fix (noise and tessellation leave them well above exact zero).
WEAK = 1e-2


def weak_directions(points: np.ndarray, k: int = 24) -> tuple[int, int]:
    """Rigid motions the shape of a cloud does not constrain in point-to-plane fitting.

    The 6x6 information matrix of point-to-plane residuals is built from the cloud's
    own normals (local principal axes of ``k`` neighbours), so a smooth surface of
    revolution is seen as such however the CAD mesh is tessellated. Rotations are
    scaled by the cloud's RMS radius, so a unit of each motion moves the points by
    about 1 mm, and eigenvalues below :data:`WEAK` times the largest are free.

    Parameters
    ----------
    points : (N, 3) array
        The registered cloud.
    k : int
        Neighbours of each point's normal.

    Returns
    -------
    rotations, translations : int
        The free subspace's dimension split into pure translations and the rest
        (rotations about some axis): a plane gives (1, 2), a cylinder (1, 1), a sphere (3, 0).
    """
    from scipy.spatial import cKDTree

    P = np.asarray(points, float)
    if len(P) < k:
        return 0, 0
    _, nn = cKDTree(P).query(P, k=k)
    nbh = P[nn] - P[nn].mean(axis=1, keepdims=True)
    normals = np.linalg.eigh(np.einsum("nki,nkj->nij", nbh, nbh))[1][:, :, 0]
    arm = P - P.mean(axis=0)
    A = np.column_stack([np.cross(arm, normals) / np.sqrt(np.mean(np.sum(arm ** 2, axis=1))), normals])
    vals, vecs = np.linalg.eigh(A.T @ A)
    free = vecs[:, vals < WEAK * vals[-1]]
    # Free directions that are pure translations: principal angles near zero with the translation axes.
    translations = int(np.sum(np.linalg.svd(free[3:], compute_uv=False) > 0.99)) if free.size else 0
    return free.shape[1] - translations, translations


def register(cloud: np.ndarray, mesh: CadMesh, init: np.ndarray | None = None, robust: bool = True) -> Registration:
    """Coarse alignment (``init`` or global features) then exact point-to-plane refinement."""
    P = np.asarray(cloud, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 6:
        raise InputError(f"cloud must be (N >= 6, 3) points, got shape {P.shape}")
    check_units(P, mesh)
    start = global_alignment(P, mesh) if init is None else np.asarray(init, float)
    if start.shape != (4, 4):
        raise InputError(f"initial transform must be 4x4, got {start.shape}")
    result = refine(P, mesh, start, robust=robust)
    if result.fitness < 0.5:
        result.warnings.append(f"only {100 * result.fitness:.0f} % of points fit the mesh: the alignment may be wrong")
    return result
