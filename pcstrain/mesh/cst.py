"""Constant strain triangles: strain of each triangle in its own plane.

For a triangle with reference edges E (2x2, in the triangle's local reference axes)
and current edges e (3x2, world), the in-plane deformation gradient is
F = e E^-1 (3x2) and C = F^T F (2x2), which no rigid motion changes. From C:

- ``stretch``: U - I, with U = sqrt(C) (rotation-free; engineering strain in uniaxial stretch)
- ``green``: (C - I) / 2
- ``log``: ln U
- ``small``: the linear CST of the tyre paper (Eq. 10): displacements measured in each
  configuration's own local axes, strain = sym(grad u). Not rotation-free.

Shear is tensor shear (e_xy = gamma_xy / 2). Local axes follow the project's
conventions: the x axis is a chosen direction projected onto the triangle's plane,
y = n x x, n oriented to a chosen side.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.choices import Measure
from pcstrain.errors import InputError

MEASURES = Measure.values()


@dataclass
class TriangleFrames:
    """Local axes of each triangle: x, y, n (M, 3) unit vectors, area (M,), and edges (M, 2, 2)."""

    x: np.ndarray
    y: np.ndarray
    n: np.ndarray
    area: np.ndarray
    edges: np.ndarray  # local coordinates of edges p2-p1 and p3-p1 as columns
    ok: np.ndarray


def triangle_frames(points: np.ndarray, triangles: np.ndarray, orient: np.ndarray, xdir: np.ndarray) -> TriangleFrames:
    """Local axes of triangles.

    Parameters
    ----------
    orient : (M, 3) or (3,)
        Each triangle's normal is flipped to have a positive component along this.
    xdir : (M, 3) or (3,)
        The direction whose projection onto the triangle's plane is the local x axis.
    """
    p1, p2, p3 = (points[triangles[:, i]] for i in range(3))
    a, b = p2 - p1, p3 - p1
    nrm = np.cross(a, b)
    area2 = np.linalg.norm(nrm, axis=1)
    ok = np.isfinite(area2) & (area2 > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = nrm / area2[:, None]
    flip = np.sum(n * orient, axis=1) < 0
    n[flip] *= -1
    xd = np.broadcast_to(np.asarray(xdir, float), n.shape)
    x = xd - np.sum(xd * n, axis=1, keepdims=True) * n
    xl = np.linalg.norm(x, axis=1)
    ok &= xl > 1e-6
    with np.errstate(invalid="ignore", divide="ignore"):
        x = x / xl[:, None]
    y = np.cross(n, x)
    edges = np.stack([np.stack([np.sum(a * x, 1), np.sum(b * x, 1)], axis=1),
                      np.stack([np.sum(a * y, 1), np.sum(b * y, 1)], axis=1)], axis=1)  # (M, 2, 2): rows x,y
    return TriangleFrames(x, y, n, area2 / 2, edges, ok)


def _inv2(M: np.ndarray) -> np.ndarray:
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    inv = np.empty_like(M)
    inv[:, 0, 0] = M[:, 1, 1]
    inv[:, 1, 1] = M[:, 0, 0]
    inv[:, 0, 1] = -M[:, 0, 1]
    inv[:, 1, 0] = -M[:, 1, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return inv / det[:, None, None]


def right_cauchy_green(ref: TriangleFrames, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """C = F^T F (M, 2, 2) of each triangle in its reference local axes."""
    p1, p2, p3 = (points[triangles[:, i]] for i in range(3))
    e = np.stack([p2 - p1, p3 - p1], axis=2)  # (M, 3, 2)
    Einv = _inv2(ref.edges)
    F = e @ Einv  # (M, 3, 2)
    return np.transpose(F, (0, 2, 1)) @ F


def _sym_fn(C: np.ndarray, fn) -> np.ndarray:
    """fn applied to the eigenvalues of symmetric 2x2 matrices."""
    w, v = np.linalg.eigh(C)
    return (v * fn(w)[:, None, :]) @ np.transpose(v, (0, 2, 1))


def strain_tensor(ref: TriangleFrames, points: np.ndarray, triangles: np.ndarray, measure: str = "stretch",
                  cur: TriangleFrames | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Strain (M, 2, 2) of each triangle between the reference and ``points``, and its validity.

    ``cur`` (the current configuration's frames) is needed only by ``small``.
    """
    if measure not in MEASURES:
        raise InputError(f"`measure` {measure!r}: choose one of {', '.join(MEASURES)}")
    ok = ref.ok & np.all(np.isfinite(points[triangles]), axis=(1, 2))
    eye = np.eye(2)
    if measure == "small":
        if cur is None:
            raise ValueError("small strain needs the current configuration's frames")
        ok &= cur.ok
        Einv = _inv2(ref.edges)
        H = cur.edges @ Einv - eye
        eps = 0.5 * (H + np.transpose(H, (0, 2, 1)))
    else:
        C = right_cauchy_green(ref, points, triangles)
        C[~ok] = eye
        if measure == "green":
            eps = 0.5 * (C - eye)
        elif measure == "stretch":
            # Closed-form square root of a 2x2 SPD matrix.
            det = np.sqrt(np.clip(C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] ** 2, 0, None))
            tr = C[:, 0, 0] + C[:, 1, 1]
            U = (C + det[:, None, None] * eye) / np.sqrt(tr + 2 * det)[:, None, None]
            eps = U - eye
        else:
            eps = _sym_fn(C, lambda w: 0.5 * np.log(np.clip(w, 1e-300, None)))
    eps[~ok] = np.nan
    return eps, ok


def components(eps: np.ndarray) -> np.ndarray:
    """(M, 5): e_xx, e_yy, e_xy, and the principal strains e_1 >= e_2."""
    exx, eyy, exy = eps[:, 0, 0], eps[:, 1, 1], 0.5 * (eps[:, 0, 1] + eps[:, 1, 0])
    mean = 0.5 * (exx + eyy)
    rad = np.sqrt((0.5 * (exx - eyy)) ** 2 + exy ** 2)
    return np.column_stack([exx, eyy, exy, mean + rad, mean - rad])
