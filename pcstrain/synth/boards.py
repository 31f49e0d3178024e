"""Calibration-board patterns as continuous functions of board coordinates (mm).

Board coordinates match :func:`pcstrain.camera.boards.object_points`: the first
target is at the origin, columns run along a, rows along b.
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from pcstrain.camera.boards import BoardSpec, object_points
from pcstrain.camera.sheet import SheetSpec
from pcstrain.synth.render import Pattern


def board_pattern(spec: BoardSpec, margin: float | None = None) -> Pattern:
    """Reflectance function of a printed board; NaN outside the sheet."""
    margin = spec.pitch * 1.5 if margin is None else margin
    pts = object_points(spec)
    lo = pts[:, :2].min(axis=0) - margin
    hi = pts[:, :2].max(axis=0) + margin
    if spec.kind == "chessboard":
        lo = lo - spec.pitch
        hi = hi + spec.pitch

    def on_sheet(a, b):
        return (a >= lo[0]) & (a <= hi[0]) & (b >= lo[1]) & (b <= hi[1])

    if spec.kind == "chessboard":
        sq = spec.pitch
        ncols, nrows = spec.cols + 1, spec.rows + 1

        def pattern(a, b):
            i = np.floor(a / sq + 1)
            j = np.floor(b / sq + 1)
            inside = (i >= 0) & (i < ncols) & (j >= 0) & (j < nrows)
            black = inside & (((i + j) % 2) == 1)
            return np.where(on_sheet(a, b), np.where(black, 0.0, 1.0), np.nan)
        return pattern

    if spec.kind in ("circles", "acircles"):
        return dot_pattern(pts[:, :2], np.full(len(pts), spec.dot_diameter), lo, hi)

    if spec.kind == "charuco":
        return charuco_pattern(spec.charuco_board(), spec.cols * spec.pitch, spec.rows * spec.pitch, margin)

    raise ValueError(f"no pattern for board kind {spec.kind!r}")


def charuco_pattern(board: "cv2.aruco.CharucoBoard", width: float, height: float, margin: float,
                    px_per_mm: float = 20.0, y_up: bool = False) -> Pattern:
    """A ChArUco board (origin at its outer corner, as OpenCV's object points) on a white sheet.

    With ``y_up`` the surface's b axis runs up the printed page (b = height - y).
    """
    size = (int(round(width * px_per_mm)), int(round(height * px_per_mm)))
    tex = board.generateImage(size, marginSize=0, borderBits=1).astype(np.float32) / 255.0

    def pattern(a, b):
        # Texels are px_per_mm^-1 wide; the texture's edge is board coordinate 0.
        xi = np.floor(np.nan_to_num(a, nan=-1.0) * px_per_mm).astype(np.int64)
        yb = height - b if y_up else b
        yi = np.floor(np.nan_to_num(yb, nan=-1.0) * px_per_mm).astype(np.int64)
        inside = (xi >= 0) & (xi < size[0]) & (yi >= 0) & (yi < size[1])
        val = np.ones(a.shape)
        val[inside] = tex[yi[inside], xi[inside]]
        on = (a >= -margin) & (a <= width + margin) & (b >= -margin) & (b <= height + margin)
        return np.where(on, val, np.nan)
    return pattern


def sheet_pattern(spec: SheetSpec, margin: float = 5.0) -> Pattern:
    """The printed cell-wall sheet as a function of (arc length from theta0, z - z0) in mm."""
    if spec.kind == "charuco":
        return charuco_pattern(spec.charuco_board(), spec.cols * spec.pitch_s_mm, spec.rows * spec.pitch_z_mm,
                               margin, y_up=True)
    j, i = np.mgrid[0:spec.rows, 0:spec.cols]
    a, b = spec.target_coords(i.ravel(), j.ravel())
    lo = (-margin - spec.pitch_s_mm / 2, -margin - spec.pitch_z_mm / 2)
    hi = (a.max() + margin + spec.pitch_s_mm / 2, b.max() + margin + spec.pitch_z_mm / 2)
    return dot_pattern(np.column_stack([a, b]), spec.dot_diameter(i.ravel(), j.ravel()), lo, hi)


def dot_pattern(centres: np.ndarray, diameters: np.ndarray, lo, hi) -> Pattern:
    """Black discs of the given diameters (mm) on a white sheet spanning ``lo``..``hi``."""
    centres = np.asarray(centres, float)
    radii = np.asarray(diameters, float) / 2
    tree = cKDTree(centres)
    reach = 2 * radii.max()

    def pattern(a, b):
        q = np.column_stack([a, b])
        ok = np.all(np.isfinite(q), axis=1)
        dist = np.full(len(q), np.inf)
        idx = np.zeros(len(q), int)
        dist[ok], idx[ok] = tree.query(q[ok], distance_upper_bound=reach)
        inside = np.isfinite(dist)
        inside[inside] = dist[inside] <= radii[idx[inside]]
        on = (a >= lo[0]) & (a <= hi[0]) & (b >= lo[1]) & (b <= hi[1])
        return np.where(on, np.where(inside, 0.0, 1.0), np.nan)
    return pattern


def look_at_pose(camera_center: np.ndarray, target: np.ndarray, tilt_deg: tuple[float, float], spin_deg: float,
                 board_center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A board pose (R, t) that puts ``board_center`` (board coords) at world ``target``,
    facing ``camera_center``, tilted about its a and b axes and spun about its normal."""
    normal = np.asarray(camera_center, float) - np.asarray(target, float)
    normal /= np.linalg.norm(normal)
    # Board normal (its +c axis) points away from the camera, as OpenCV expects.
    z = -normal
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R0 = np.column_stack([x, y, z])
    ta, tb = np.radians(tilt_deg)
    Ra = cv2.Rodrigues(np.array([ta, 0.0, 0.0]))[0]
    Rb = cv2.Rodrigues(np.array([0.0, tb, 0.0]))[0]
    Rc = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(spin_deg)]))[0]
    R = R0 @ Ra @ Rb @ Rc
    t = np.asarray(target, float) - R @ np.array([board_center[0], board_center[1], 0.0])
    return R, t
