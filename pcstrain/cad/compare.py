"""Point-to-mesh error distributions and the comparison report (written by :mod:`pcstrain.io.cad_files`)."""
from __future__ import annotations

import numpy as np

from pcstrain.cad.meshes import CadMesh
from pcstrain.cad.registration import Registration, register
from pcstrain.errors import InputError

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
