"""Calibration-board patterns as continuous functions of board coordinates (mm).

Board coordinates match :func:`pcstrain.camera.boards.object_points`: the first
target is at the origin, columns run along a, rows along b.
"""
from __future__ import annotations

import cv2
import numba
import numpy as np
from scipy.spatial import cKDTree

from pcstrain.camera.boards import BoardSpec, object_points
from pcstrain.camera.sheet import SheetSpec
from pcstrain.camera.model import Camera
from pcstrain.synth.render import Pattern, supersample_offsets


def board_sheet(spec: BoardSpec, margin: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Board coordinates (lo, hi) of the printed sheet's corners (see :func:`board_pattern`)."""
    margin = spec.pitch * 1.5 if margin is None else margin
    pts = object_points(spec)
    grow = margin + (spec.pitch if spec.kind == "chessboard" else 0.0)
    return pts[:, :2].min(axis=0) - grow, pts[:, :2].max(axis=0) + grow


def board_pattern(spec: BoardSpec, margin: float | None = None) -> Pattern:
    """Reflectance function of a printed board; NaN outside the sheet."""
    margin = spec.pitch * 1.5 if margin is None else margin
    pts = object_points(spec)
    lo, hi = board_sheet(spec, margin)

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


def markerdot_pattern(spec: BoardSpec, extent: tuple[int, int, int, int], dot_mm: float | None = None,
                      hole_ratio: float = 0.5, white_on_black: bool = False) -> Pattern:
    """A marker-dot plate: dots at grid steps (i, j) * pitch for ``i0 <= i <= i1``, ``j0 <= j <= j1``.

    The three markers, at (0, 0), (NX, 0) and (0, NY), are rings whose hole is
    ``hole_ratio`` of the dot diameter. The sheet runs one pitch beyond the outer dots.
    """
    r = (dot_mm or spec.dot_diameter or 0.5 * spec.pitch) / 2
    params = np.array([spec.pitch, r, hole_ratio * r, *extent, spec.cols, spec.rows, float(white_on_black)])

    def pattern(a, b):
        shape = np.shape(a)
        out = _markerdot_reflectance(np.ascontiguousarray(a, float).ravel(), np.ascontiguousarray(b, float).ravel(),
                                     params)
        return out.reshape(shape)
    return pattern


@numba.njit(parallel=True, cache=True)
def _markerdot_reflectance(a: np.ndarray, b: np.ndarray, params: np.ndarray) -> np.ndarray:
    p, r, hole, i0, i1, j0, j1, nx, ny, invert = params
    out = np.empty(a.size)
    for k in numba.prange(a.size):
        x, y = a[k], b[k]
        if not (x >= (i0 - 1) * p and x <= (i1 + 1) * p and y >= (j0 - 1) * p and y <= (j1 + 1) * p):
            out[k] = np.nan
            continue
        fi, fj = np.round(x / p), np.round(y / p)
        rr = np.hypot(x - fi * p, y - fj * p)
        marker = (fj == 0 and (fi == 0 or fi == nx)) or (fi == 0 and fj == ny)
        dot = i0 <= fi <= i1 and j0 <= fj <= j1 and rr <= r and not (marker and rr < hole)
        out[k] = (1.0 if dot else 0.0) if invert else (0.0 if dot else 1.0)
    return out


def photograph(image: np.ndarray, rng: np.random.Generator, gradient: float = 0.3, blur: float = 0.8,
               noise: float = 1.0, jpeg_quality: int | None = 90) -> np.ndarray:
    """What a camera makes of a rendered image: a linear lighting gradient of +-``gradient`` in a
    random direction with mild vignetting, Gaussian blur (sigma px), noise (grey levels) and JPEG."""
    h, w = image.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    xn, yn = (2 * xx - w) / w, (2 * yy - h) / h
    ang = rng.uniform(0, 2 * np.pi)
    light = (1 + gradient * (np.cos(ang) * xn + np.sin(ang) * yn) / np.sqrt(2)) * (1 - 0.08 * (xn ** 2 + yn ** 2) / 2)
    out = np.asarray(image, float) * light
    if blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur)
    out = np.clip(np.round(out + rng.normal(0, noise, out.shape)), 0, 255).astype(np.uint8)
    if jpeg_quality:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out


def render_plane_views(camera: Camera, poses: list[tuple[np.ndarray, np.ndarray]], pattern: Pattern,
                       supersample: int = 2, dark: float = 25.0, bright: float = 190.0, background: float = 60.0,
                       rows_per_chunk: int = 64, sheet: tuple[np.ndarray, np.ndarray] | None = None) -> list[np.ndarray]:
    """Noise-free float images of a planar board in several world poses (R, t) seen by one camera.

    Exact back-projection and supersampling as :func:`pcstrain.synth.render.render`:
    each sample's undistorted ray (computed once for all poses) meets the board plane
    where the inverse of the plane's homography maps it. Given ``sheet``, the board
    coordinates (lo, hi) of a rectangle outside which ``pattern`` is NaN, each pose's
    pattern is evaluated only in the pixel box that rectangle projects into (the rest
    is background): several times faster for boards that fill a small part of the image.
    """
    w, h = camera.image_size
    ox, oy = supersample_offsets(supersample)
    inverse = []
    for R, t in poses:  # board -> camera frame, then the plane's homography [r1 r2 t]
        Rc, tc = camera.R @ np.asarray(R, float), camera.R @ np.asarray(t, float) + camera.t
        inverse.append(np.linalg.inv(np.column_stack([Rc[:, 0], Rc[:, 1], tc])))
    boxes = [(0, 0, w, h)] * len(poses) if sheet is None else [_sheet_box(camera, R, t, sheet) for R, t in poses]
    out = [np.full((h, w), float(background)) for _ in poses]
    n = len(ox)
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        todo = [k for k, (_, y0, _, y1) in enumerate(boxes) if y0 < r1 and y1 > r0]
        if not todo:
            continue
        c0, c1 = min(boxes[k][0] for k in todo), max(boxes[k][2] for k in todo)
        yy, xx = np.mgrid[r0:r1, c0:c1].astype(float)
        xn = camera.pixels_to_normalized(np.column_stack([(xx[..., None] + ox).ravel(), (yy[..., None] + oy).ravel()]))
        xn = xn.reshape(r1 - r0, c1 - c0, n, 2)
        for k in todo:
            x0, y0, x1, y1 = boxes[k]
            ya, yb = max(y0, r0) - r0, min(y1, r1) - r0
            part = xn[ya:yb, x0 - c0:x1 - c0]
            x, y = part[..., 0].ravel(), part[..., 1].ravel()
            Hi, img = inverse[k], out[k]
            with np.errstate(invalid="ignore", divide="ignore"):
                wgt = Hi[2, 0] * x + Hi[2, 1] * y + Hi[2, 2]
                a = (Hi[0, 0] * x + Hi[0, 1] * y + Hi[0, 2]) / wgt
                b = (Hi[1, 0] * x + Hi[1, 1] * y + Hi[1, 2]) / wgt
                # The ray meets the plane in front of the camera where s = 1 / wgt > 0.
                a[~(wgt > 0)] = np.nan
                refl = pattern(a, b)
            hit = np.isfinite(refl)
            val = np.where(hit, dark + (bright - dark) * np.nan_to_num(refl), background)
            img[r0 + ya:r0 + yb, x0:x1] = val.reshape(yb - ya, x1 - x0, n).mean(axis=2)
    return out


def _sheet_box(camera: Camera, R: np.ndarray, t: np.ndarray, sheet) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), clipped to the image, that holds the board rectangle ``sheet``
    at world pose (R, t): its outline sampled densely (lens distortion bends its edges) plus 3 px."""
    (alo, blo), (ahi, bhi) = sheet
    a, b = np.meshgrid(np.linspace(alo, ahi, 40), np.linspace(blo, bhi, 40))
    uv = camera.project(np.column_stack([a.ravel(), b.ravel(), np.zeros(a.size)]) @ np.asarray(R, float).T + t)
    w, h = camera.image_size
    if not np.isfinite(uv).all():  # part of it behind the camera or past the lens's fold: trace it all
        return 0, 0, w, h
    x0, y0 = np.clip(np.floor(uv.min(axis=0)).astype(int) - 3, 0, [w, h])
    x1, y1 = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 4, 0, [w, h])
    return int(x0), int(y0), int(max(x1, x0)), int(max(y1, y0))


def plate_poses(rig_centres: np.ndarray, aim: np.ndarray, n: int, rng: np.random.Generator,
                tilt: float = 35.0, shift: tuple[float, float, float] = (25.0, 20.0, 40.0)) -> list:
    """``n`` random plate poses (world R, t) about ``aim``, facing the mean of ``rig_centres``: tilts
    up to ``tilt`` degrees about both plate axes, any spin, shifts up to ``shift`` mm."""
    middle = np.mean(np.asarray(rig_centres, float).reshape(-1, 3), axis=0)
    poses = []
    for _ in range(n):
        target = np.asarray(aim, float) + rng.uniform(-1, 1, 3) * np.asarray(shift)
        poses.append(look_at_pose(middle, target, tuple(rng.uniform(-tilt, tilt, 2)), rng.uniform(-180, 180),
                                  np.zeros(2)))
    return poses
