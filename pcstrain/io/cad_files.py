"""cad-compare's files: the 4x4 initial transform in, report.json out."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError
from pcstrain.io.jsonio import write_json


def write_cad_report(report: dict, path: str | os.PathLike) -> None:
    """The comparison's report.json as strict JSON (a NaN statistic is null).

    Parameters
    ----------
    report : dict
        From :func:`pcstrain.cad.compare.compare`.
    path : path-like
    """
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
