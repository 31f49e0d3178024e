"""Sub-pixel chessboard corners by the saddle point of the blurred image.

After a Gaussian blur, an X-junction seen under any locally affine map is
point-symmetric about the corner, so the corner is exactly where the gradient
vanishes. A weighted quadratic fitted in a window re-centred on each estimate
(sampled by bilinear interpolation) converges to that point; on rendered boards
this is several times more accurate than ``cv2.cornerSubPix``.
"""
from __future__ import annotations

import cv2
import numpy as np


def corner_sigma(points: np.ndarray, cols: int, rows: int) -> float:
    """Blur scale for a detected grid: a fraction of the smallest corner spacing, 1-3 px."""
    grid = points.reshape(rows, cols, 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
    return float(np.clip(0.12 * spacing, 1.0, 3.0))


def window_inside(shape: tuple[int, ...], points: np.ndarray, sigma: float) -> np.ndarray:
    """Which corners (N, 2) have :func:`refine_corners`' whole window at ``sigma`` inside an image
    of ``shape``; past the border the window is padded and the saddle biased (2.3 px measured
    6 px from the edge through a 90-degree lens).

    Parameters
    ----------
    shape : tuple of int
        The image's (H, W, ...).
    points : (N, 2) ndarray
        Corner pixels.
    sigma : float
        Blur scale, px.

    Returns
    -------
    (N,) bool ndarray
    """
    reach = int(np.ceil(2.5 * sigma)) + 1
    h, w = shape[:2]
    p = np.asarray(points, float).reshape(-1, 2)
    return np.all((p >= reach) & (p <= [w - 1 - reach, h - 1 - reach]), axis=1)


def refine_corners_inside(image: np.ndarray, points: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine_corners` with the blur scale shrunk (down to 1 px) for corners near the image's
    border, so that each one's window stays inside; corners too near it even then are dropped.

    Parameters
    ----------
    image : (H, W) ndarray
    points : (N, 2) ndarray
        Corner estimates.
    sigma : float
        Blur scale away from the border, px.

    Returns
    -------
    points : (N, 2) ndarray
        Refined corners (the input where dropped).
    keep : (N,) bool ndarray
        False for the dropped corners.
    """
    out = np.array(points, dtype=float).reshape(-1, 2)
    keep = np.zeros(len(out), bool)
    for s in sorted({sigma, *np.arange(1.0, sigma, 0.5)}, reverse=True):
        todo = ~keep & window_inside(image.shape, out, s)
        if todo.any():
            out[todo] = refine_corners(image, out[todo], s)
            keep |= todo & window_inside(image.shape, out, s)
    return out, keep


def refine_corners(image: np.ndarray, points: np.ndarray, sigma: float = 2.0, iterations: int = 5) -> np.ndarray:
    """Refine corner estimates (N, 2) to the blurred image's saddle points.

    A corner whose fit is not a saddle, or which moves by more than the window
    half-width, keeps its input position.
    """
    half = int(np.ceil(2.5 * sigma))
    n = 2 * half + 1
    blurred = cv2.GaussianBlur(np.asarray(image, np.float32), (0, 0), sigma)
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1].astype(float)
    x, y = xx.ravel(), yy.ravel()
    w = np.exp(-(x ** 2 + y ** 2) / (2 * (half / 1.5) ** 2))
    A = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    fit = np.linalg.solve(A.T @ (A * w[:, None]), (A * w[:, None]).T)  # (6, n*n)
    out = np.array(points, dtype=float).reshape(-1, 2).copy()
    start = out.copy()
    for _ in range(iterations):
        patches = np.stack([cv2.getRectSubPix(blurred, (n, n), (float(px), float(py))).ravel()
                            for px, py in out]).astype(float)
        a, b, c, d, e, _ = fit @ patches.T
        det = 4 * a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (-2 * c * d + b * e) / det
            dy = (b * d - 2 * a * e) / det
        ok = (det < 0) & np.isfinite(dx) & np.isfinite(dy)
        out[ok, 0] += dx[ok]
        out[ok, 1] += dy[ok]
        if np.all(np.abs(dx[ok]) < 1e-4) and np.all(np.abs(dy[ok]) < 1e-4):
            break
    lost = np.linalg.norm(out - start, axis=1) > half
    out[lost] = start[lost]
    return out
