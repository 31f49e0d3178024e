"""Point-to-mesh error distributions and the comparison report (written by :mod:`pcstrain.io.cad_files`)."""
from __future__ import annotations

from dataclasses import dataclass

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


@dataclass
class Comparison:
    """A measured cloud against its CAD mesh.

    Attributes
    ----------
    report : dict
        report.json's content: the transform, :func:`error_statistics`, the fit's figures and warnings.
    distances : (M,) ndarray
        Signed point-to-mesh distance (mm) of each measured point, after registration.
    registration : Registration
        The rigid fit, cloud to CAD.
    measured : (N,) bool ndarray
        Which of the cloud's points were measured (those with finite coordinates).
    aligned : (M, 3) ndarray
        The measured points in the CAD's frame, mm.
    """

    report: dict
    distances: np.ndarray
    registration: Registration
    measured: np.ndarray
    aligned: np.ndarray


def compare(cloud: np.ndarray, mesh: CadMesh, init: np.ndarray | None = None, robust: bool = True,
            name: str | None = None) -> Comparison:
    """Register a cloud to a CAD mesh (ICP) and measure its point-to-mesh distances.

    Parameters
    ----------
    cloud : (N, 3) ndarray
        Measured points, mm; points with a NaN or Inf coordinate are left out (and warned about).
    mesh : CadMesh
    init : (4, 4) ndarray, optional
        Initial cloud-to-CAD transform; None searches globally first.
    robust : bool
        Tukey-weighted ICP (outliers do not pull the fit).
    name : str, optional
        What the cloud is (its file), for the message.

    Returns
    -------
    Comparison

    Raises
    ------
    InputError
        When no point of the cloud is finite, or the registration fails.
    """
    P = np.asarray(cloud, float).reshape(-1, 3)
    finite = np.all(np.isfinite(P), axis=1)
    warnings = list(mesh.warnings)
    if not finite.all():
        warnings.append(f"{int((~finite).sum())} points with NaN or Inf coordinates were left out")
    P = P[finite]
    if len(P) == 0:
        raise InputError(f"{name + ': ' if name else ''}the cloud has no finite points (every coordinate NaN or Inf)")
    reg = register(P, mesh, init, robust)
    aligned = reg.apply(P)
    d = mesh.signed_distance(aligned)
    report = {"transform": reg.transform.tolist(), **error_statistics(d), "n_inliers": reg.n_inliers,
              "fitness": reg.fitness, "icp_iterations": reg.iterations, "converged": reg.converged,
              "warnings": warnings + reg.warnings}
    return Comparison(report, d, reg, finite, aligned)


def compare_many(clouds: dict[str, np.ndarray], mesh: CadMesh, **kwargs) -> dict:
    """Side-by-side reports of several clouds of the same part (e.g. narrow against wide baseline).

    Parameters
    ----------
    clouds : dict of (N, 3) ndarray
        By name.
    mesh : CadMesh
    **kwargs
        As :func:`compare` takes them.

    Returns
    -------
    dict
        Name -> the :attr:`Comparison.report`.
    """
    return {name: compare(c, mesh, **kwargs).report for name, c in clouds.items()}
