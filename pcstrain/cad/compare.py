"""Point-to-mesh error distributions and the comparison report (report.json)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.cad.meshes import CadMesh
from pcstrain.cad.registration import Registration, register
from pcstrain.errors import InputError
from pcstrain.io.jsonio import write_json

TOLERANCES_MM = (0.05, 0.1, 0.25, 0.5, 1.0)


def error_statistics(d: np.ndarray, bins: int = 50, tolerances=TOLERANCES_MM) -> dict:
    """RMSE, percentiles of |d|, fractions within tolerances and a histogram covering every point."""
    d = np.asarray(d, float)
    a = np.abs(d)
    top = float(np.max(a)) if len(a) else 0.0
    edges = np.linspace(-top, top, bins + 1) if top > 0 else np.linspace(-1e-9, 1e-9, bins + 1)
    counts, _ = np.histogram(np.clip(d, edges[0], edges[-1]), edges)
    return {
        "n_points": int(len(d)),
        "rmse_mm": float(np.sqrt(np.mean(d ** 2))),
        "mean_mm": float(np.mean(d)),
        "p50_mm": float(np.percentile(a, 50)),
        "p95_mm": float(np.percentile(a, 95)),
        "p99_mm": float(np.percentile(a, 99)),
        "max_mm": top,
        "within": {f"{t:g}": float(np.mean(a <= t)) for t in tolerances},
        "histogram": {"edges_mm": edges.tolist(), "counts": counts.astype(int).tolist()},
    }


def compare(cloud: np.ndarray, mesh: CadMesh, init: np.ndarray | None = None, robust: bool = True) -> tuple[dict, np.ndarray, Registration]:
    """Register and measure; returns the report, signed distances (per finite point) and the fit."""
    P = np.asarray(cloud, float).reshape(-1, 3)
    finite = np.all(np.isfinite(P), axis=1)
    warnings = list(mesh.warnings)
    if not finite.all():
        warnings.append(f"{int((~finite).sum())} points with NaN or Inf coordinates were left out")
    P = P[finite]
    if len(P) == 0:
        raise InputError("the cloud has no finite points (every coordinate NaN or Inf)")
    reg = register(P, mesh, init, robust)
    d = mesh.signed_distance(reg.apply(P))
    report = {"transform": reg.transform.tolist(), **error_statistics(d), "n_inliers": reg.n_inliers,
              "fitness": reg.fitness, "icp_iterations": reg.iterations, "converged": reg.converged,
              "warnings": warnings + reg.warnings}
    return report, d, reg


def compare_many(clouds: dict[str, np.ndarray], mesh: CadMesh, **kwargs) -> dict:
    """Side-by-side reports of several clouds of the same part (e.g. narrow against wide baseline)."""
    return {name: compare(c, mesh, **kwargs)[0] for name, c in clouds.items()}


def write_report(report: dict, path: str | os.PathLike) -> None:
    """report.json as strict JSON (a NaN statistic is null)."""
    write_json(report, path)


#: How far a --init matrix's rotation block may stray from a rotation (printed digits), and
#: its last row from 0 0 0 1; within it the rotation is snapped to the nearest one.
RIGID_TOL = 1e-4


def read_transform(path: str | os.PathLike) -> np.ndarray:
    """A rigid 4x4 matrix from a text file (whitespace or commas).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    (4, 4) ndarray
        Rotation block snapped to the nearest rotation (within :data:`RIGID_TOL`).

    Raises
    ------
    InputError
        Not a 4x4 matrix of finite numbers, or not a rigid motion (scaled, sheared,
        mirrored, or a last row other than 0 0 0 1).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such transform file")
    try:
        T = np.loadtxt(path, delimiter="," if "," in path.read_text() else None, ndmin=2)
    except ValueError:
        raise InputError(f"{path}: not a 4x4 matrix of numbers") from None
    if T.shape != (4, 4):
        raise InputError(f"{path}: not a 4x4 matrix of numbers (shape {T.shape[0]}x{T.shape[1]})")
    if not np.all(np.isfinite(T)):
        raise InputError(f"{path}: the 4x4 matrix holds {int(np.sum(~np.isfinite(T)))} NaN or Inf entries")
    R = T[:3, :3]
    if np.max(np.abs(T[3] - [0, 0, 0, 1])) > RIGID_TOL:
        raise InputError(f"{path}: last row is {' '.join(f'{v:g}' for v in T[3])}, a rigid transform's is 0 0 0 1")
    det = float(np.linalg.det(R))
    if det < 0:
        raise InputError(f"{path}: the 3x3 block is a mirror (det {det:.4g}), not a rotation")
    off = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if off > RIGID_TOL:
        raise InputError(f"{path}: the 3x3 block is not a rotation (|R R^T - I| = {off:.3g}, det {det:.4g}): "
                         "cad-compare fits rigid motions only")
    u, _, vt = np.linalg.svd(R)
    T = T.copy()
    T[:3, :3] = u @ vt
    T[3] = [0, 0, 0, 1]
    return T
