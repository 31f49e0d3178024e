"""Best-fit rigid motion between two clouds (Kabsch / Umeyama without scale)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.errors import InputError


@dataclass(frozen=True)
class RigidMotion:
    """``current ~ R @ reference + t``; ``rms`` is the residual after the fit (mm)."""

    R: np.ndarray
    t: np.ndarray
    rms: float

    @property
    def angle_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(self.R) - 1) / 2, -1, 1))))

    def remove(self, current: np.ndarray) -> np.ndarray:
        """Current points with this motion undone (moved back onto the reference)."""
        return (np.asarray(current, float) - self.t) @ self.R


def fit_rigid(reference: np.ndarray, current: np.ndarray, mask: np.ndarray | None = None) -> RigidMotion:
    """Least-squares rotation and translation taking ``reference`` onto ``current``.

    Only points finite in both (and in ``mask`` when given, e.g. a chosen region) count.
    """
    A = np.asarray(reference, float)
    B = np.asarray(current, float)
    use = np.all(np.isfinite(A), axis=1) & np.all(np.isfinite(B), axis=1)
    if mask is not None:
        use &= np.asarray(mask, bool)
    if use.sum() < 3:
        raise InputError(f"rigid-body fit: {int(use.sum())} points valid in both frames, need at least 3")
    a, b = A[use], B[use]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, s, Vt = np.linalg.svd(H)
    if s[1] < 1e-12 * max(s[0], 1e-300):
        raise InputError("rigid-body fit: the points are collinear, the rotation is undetermined")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    t = cb - R @ ca
    res = b - (a @ R.T + t)
    return RigidMotion(R, t, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))))
