"""Board calibration (Zhang's method through OpenCV): chessboard, circle grids, ChArUco.

Detection gives, per view, the board's object points and their image points; the
calibration rejects outlier views by their reprojection error and reports every
view's error, the rejected list and the final RMS.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from pcstrain.camera.corners import corner_sigma, refine_corners
from pcstrain.camera.model import LENS_MODELS, Camera
from pcstrain.camera.rig import Rig
from pcstrain.errors import InputError

log = logging.getLogger(__name__)

#: Fewest good views a calibration accepts (each view gives 8 constraints minus 6 pose).
MIN_VIEWS = 4
#: A view is an outlier when its RMS exceeds this many times the median view RMS ...
OUTLIER_FACTOR = 3.0
#: ... and is also above this absolute floor in pixels (tiny errors are never outliers).
OUTLIER_FLOOR_PX = 0.2

_KINDS = ("chessboard", "circles", "acircles", "charuco")


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board.

    ``cols`` x ``rows`` are inner corners for a chessboard (OpenCV's pattern size),
    dots for circle grids, and squares for ChArUco. ``pitch`` is the square size
    or dot spacing in mm.
    """

    kind: str
    cols: int
    rows: int
    pitch: float
    marker: float = 0.0
    dictionary: str = "DICT_5X5_100"
    dot_diameter: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise InputError(f"board kind {self.kind!r} is not one of {', '.join(_KINDS)}")
        if self.cols < 2 or self.rows < 2 or not self.pitch > 0:
            raise InputError(f"board {self.kind}:{self.cols}:{self.rows}:{self.pitch}: need cols, rows >= 2 and pitch > 0")
        if self.kind == "charuco" and not 0 < self.marker < self.pitch:
            raise InputError(f"charuco board: marker size {self.marker} must be between 0 and the square size {self.pitch}")
        if self.kind in ("circles", "acircles") and self.dot_diameter <= 0:
            object.__setattr__(self, "dot_diameter", 0.5 * self.pitch)

    def charuco_board(self) -> "cv2.aruco.CharucoBoard":
        try:
            dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        except AttributeError:
            raise InputError(f"charuco board: unknown ArUco dictionary {self.dictionary!r}") from None
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.pitch, self.marker, dic)


def parse_board(text: str) -> BoardSpec:
    """Parse ``chessboard:COLS:ROWS:SQUARE_MM``, ``circles:COLS:ROWS:PITCH_MM``,
    ``acircles:COLS:ROWS:PITCH_MM`` or ``charuco:COLS:ROWS:SQUARE_MM:MARKER_MM[:DICT]``."""
    parts = text.split(":")
    kind = parts[0].lower()
    want = 5 if kind == "charuco" else 4
    if kind not in _KINDS or len(parts) < want or len(parts) > want + 1:
        raise InputError(f"board {text!r}: expected chessboard|circles|acircles:COLS:ROWS:PITCH_MM "
                         "or charuco:COLS:ROWS:SQUARE_MM:MARKER_MM[:DICT]")
    try:
        cols, rows = int(parts[1]), int(parts[2])
        pitch = float(parts[3])
        marker = float(parts[4]) if kind == "charuco" else 0.0
    except ValueError:
        raise InputError(f"board {text!r}: COLS and ROWS must be integers, sizes numbers") from None
    if kind == "charuco":
        dic = parts[5] if len(parts) > 5 else "DICT_5X5_100"
        return BoardSpec(kind, cols, rows, pitch, marker=marker, dictionary=dic)
    dot = float(parts[4]) if len(parts) > 4 else 0.0
    return BoardSpec(kind, cols, rows, pitch, dot_diameter=dot)


def object_points(spec: BoardSpec) -> np.ndarray:
    """Board targets (N, 3) in mm, in the order the detector reports them."""
    if spec.kind == "charuco":
        return np.asarray(spec.charuco_board().getChessboardCorners(), float).reshape(-1, 3)
    j, i = np.mgrid[0:spec.rows, 0:spec.cols]
    if spec.kind == "acircles":
        a = (2 * i + j % 2) * spec.pitch
    else:
        a = i * spec.pitch
    return np.column_stack([a.ravel(), (j * spec.pitch).ravel(), np.zeros(i.size)]).astype(float)


@dataclass
class Detection:
    """Targets found in one image: their indices into :func:`object_points` and pixels."""

    ids: np.ndarray
    image_points: np.ndarray


def detect(spec: BoardSpec, image: np.ndarray) -> Detection | None:
    """Find the board in an 8-bit grey image; ``None`` when it is not found."""
    n_all = spec.cols * spec.rows
    if spec.kind == "chessboard":
        flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCornersSB(image, (spec.cols, spec.rows), flags=flags)
        if not ok:  # the classic detector copes better with some blur and glare
            classic = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            ok, corners = cv2.findChessboardCorners(image, (spec.cols, spec.rows), flags=classic)
        if not ok:
            return None
        pts = np.asarray(corners, float).reshape(-1, 2)
        pts = refine_corners(image, pts, corner_sigma(pts, spec.cols, spec.rows))
        return Detection(np.arange(n_all), _orient_chessboard(image, pts, spec.cols, spec.rows))
    if spec.kind in ("circles", "acircles"):
        flag = cv2.CALIB_CB_SYMMETRIC_GRID if spec.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        params = cv2.SimpleBlobDetector_Params()
        params.maxArea = image.size / 4
        params.minArea = 8
        detector = cv2.SimpleBlobDetector_create(params)
        ok, centres = cv2.findCirclesGrid(image, (spec.cols, spec.rows), flags=flag, blobDetector=detector)
        if not ok:
            return None
        return Detection(np.arange(n_all), np.asarray(centres, float).reshape(-1, 2))
    board = spec.charuco_board()
    corners, ids, marker_corners, _ = cv2.aruco.CharucoDetector(board).detectBoard(image)
    if ids is None or len(ids) < 6:
        return None
    pts = np.asarray(corners, float).reshape(-1, 2)
    # Square size in pixels from the detected markers' sides sets the blur scale.
    side = np.median([np.linalg.norm(np.diff(np.asarray(m).reshape(-1, 2), axis=0), axis=1).mean() for m in marker_corners])
    sigma = float(np.clip(0.12 * side * spec.pitch / spec.marker, 1.0, 3.0))
    return Detection(np.asarray(ids, int).ravel(), refine_corners(image, pts, sigma))


def _square_level(image: np.ndarray, grid: np.ndarray, corner: tuple[int, int], inward: tuple[int, int]) -> float:
    """Grey level of the board square between a corner and its diagonal neighbour inwards."""
    x, y = (grid[corner] + grid[corner[0] + inward[0], corner[1] + inward[1]]) / 2
    h, w = image.shape[:2]
    xi, yi = int(np.clip(round(x), 1, w - 2)), int(np.clip(round(y), 1, h - 2))
    return float(np.median(image[yi - 1:yi + 2, xi - 1:xi + 2]))


def _orient_chessboard(image: np.ndarray, pts: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Put the corners in one canonical order whichever detector found them.

    The only ambiguity left by a detector is a half turn of the index order. When
    cols + rows is odd the squares just inside the two end corners differ in colour,
    and the first corner is the one next to the white square (as OpenCV's
    sector-based detector reports it). When cols + rows is even the board maps onto itself under
    a half turn; the first corner is then the one nearer the image's top-left, which
    keeps the cameras of a rig in agreement.
    """
    grid = pts.reshape(rows, cols, 2)
    if (cols + rows) % 2:
        first = _square_level(image, grid, (0, 0), (1, 1))
        last = _square_level(image, grid, (rows - 1, cols - 1), (-1, -1))
        flip = first < last
    else:
        flip = pts[0].sum() > pts[-1].sum()
    return pts[::-1].copy() if flip else pts


@dataclass
class CalibrationReport:
    """What a calibration did: per-view errors, which views were dropped and why."""

    rms_px: float
    view_names: list[str]
    view_rms_px: list[float]
    skipped: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"{name}: {err:.3f} px" for name, err in zip(self.view_names, self.view_rms_px)]
        if self.skipped:
            out.append(f"board not found (skipped): {', '.join(self.skipped)}")
        if self.rejected:
            out.append(f"outlier views rejected: {', '.join(self.rejected)}")
        out.append(f"RMS reprojection error {self.rms_px:.4f} px over {len(self.view_names)} views")
        return out


def _outliers(errors: np.ndarray) -> np.ndarray:
    limit = max(OUTLIER_FACTOR * float(np.median(errors)), OUTLIER_FLOOR_PX)
    return errors > limit


def _need_views(n: int, what: str) -> None:
    if n < MIN_VIEWS:
        raise InputError(f"{what}: only {n} usable views, need at least {MIN_VIEWS}")


def _view_rms(obj, img, rvec, tvec, K, dist, lens: str = "standard") -> float:
    cam = Camera(K=K, dist=np.ravel(dist)[:LENS_MODELS[lens]], R=cv2.Rodrigues(np.asarray(rvec, float))[0],
                 t=np.ravel(tvec), model=lens)
    proj = cam.project(np.asarray(obj, float).reshape(-1, 3))
    return float(np.sqrt(np.mean(np.sum((proj - np.asarray(img, float).reshape(-1, 2)) ** 2, axis=1))))


#: OpenCV flags of each lens model for calibrateCamera / stereoCalibrate.
_LENS_FLAGS = {"standard": 0, "rational": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL}
_FISHEYE_FLAGS = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def _check_lens(lens: str) -> None:
    if lens not in LENS_MODELS:
        raise InputError(f"lens model {lens!r} is not one of {', '.join(LENS_MODELS)}")


def _calibrate_mono(obj: list, img: list, size: tuple[int, int], lens: str, flags: int):
    """One camera's (rms, K, dist, rvecs, tvecs) by OpenCV's calibration for ``lens``."""
    if lens == "fisheye":
        rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
            [o.reshape(-1, 1, 3).astype(np.float64) for o in obj], [p.reshape(-1, 1, 2).astype(np.float64) for p in img],
            size, None, None, flags=_FISHEYE_FLAGS | flags, criteria=_CRITERIA)
    else:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None, flags=flags | _LENS_FLAGS[lens])
    return rms, K, np.ravel(dist)[:LENS_MODELS[lens]], rvecs, tvecs


def _calibrate_pair(obj: list, il: list, ir: list, size_l, size_r, lens: str, flags: int,
                    singles: tuple[tuple[list, list], tuple[list, list]] = (([], []), ([], []))):
    """(rms, K1, d1, K2, d2, R, T, per-view RMS) of a stereo pair: each camera alone, then refined together.

    ``singles`` holds, per camera, (object points, image points) of views only that camera
    saw: they enter its intrinsics (a wide lens's corners are often seen by one camera
    only), which the joint fit then holds fixed.
    """
    _, K1, d1, _, _ = _calibrate_mono(obj + singles[0][0], il + singles[0][1], size_l, lens, flags)
    _, K2, d2, _, _ = _calibrate_mono(obj + singles[1][0], ir + singles[1][1], size_r, lens, flags)
    if singles[0][0] or singles[1][0]:
        flags |= cv2.fisheye.CALIB_FIX_INTRINSIC if lens == "fisheye" else cv2.CALIB_FIX_INTRINSIC
    if lens == "fisheye":
        o64 = [o.reshape(-1, 1, 3).astype(np.float64) for o in obj]
        out = cv2.fisheye.stereoCalibrate(
            o64, [p.reshape(-1, 1, 2).astype(np.float64) for p in il], [p.reshape(-1, 1, 2).astype(np.float64) for p in ir],
            K1, d1, K2, d2, size_l, flags=_FISHEYE_FLAGS | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS | flags,
            criteria=_CRITERIA)
        rms, K1, d1, K2, d2, R, T, rvecs, tvecs = out
        R, T = np.asarray(R, float), np.ravel(T)
        Rv = [cv2.Rodrigues(np.asarray(r, float))[0] for r in rvecs]
        errs = np.array([np.hypot(_view_rms(o, a, r, t, K1, d1, lens), _view_rms(o, b, cv2.Rodrigues(R @ Rr)[0],
                                                                                    R @ np.ravel(t) + T, K2, d2, lens))
                         / np.sqrt(2) for o, a, b, r, t, Rr in zip(obj, il, ir, rvecs, tvecs, Rv)])
        return rms, K1, np.ravel(d1), K2, np.ravel(d2), R, T, errs
    out = cv2.stereoCalibrateExtended(
        obj, il, ir, K1, d1, K2, d2, size_l, None, None,
        flags=flags | _LENS_FLAGS[lens] | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=_CRITERIA)
    rms, K1, d1, K2, d2, R, T = out[:7]
    per_view = np.asarray(out[-1], float).reshape(len(obj), -1)
    n = LENS_MODELS[lens]
    return rms, K1, np.ravel(d1)[:n], K2, np.ravel(d2)[:n], R, np.ravel(T), np.sqrt(np.mean(per_view ** 2, axis=1))


def _detect_all(spec: BoardSpec, images: list[np.ndarray], names: list[str]) -> tuple[list, list[str]]:
    dets, skipped = [], []
    for img, name in zip(images, names):
        d = detect(spec, img)
        if d is None:
            log.warning("%s: board not found, view skipped", name)
            skipped.append(name)
        dets.append(d)
    return dets, skipped


def _image_size(images: list[np.ndarray], names: list[str]) -> tuple[int, int]:
    h, w = images[0].shape[:2]
    for img, name in zip(images, names):
        if img.shape[:2] != (h, w):
            raise InputError(f"{name}: image is {img.shape[1]}x{img.shape[0]}, the first is {w}x{h}")
    return w, h


def calibrate_camera(spec: BoardSpec, images: list[np.ndarray], names: list[str] | None = None,
                     flags: int = 0, lens: str = "standard") -> tuple[Camera, CalibrationReport]:
    """Calibrate one camera from views of a board (8-bit grey images).

    The camera's extrinsics are those of the first accepted view (board frame to
    camera frame). ``lens`` is the lens model to fit (standard, rational or fisheye).
    """
    _check_lens(lens)
    names = names or [f"view {i}" for i in range(len(images))]
    size = _image_size(images, names)
    dets, skipped = _detect_all(spec, images, names)
    obj_all = object_points(spec)
    keep = [i for i, d in enumerate(dets) if d is not None]
    rejected: list[str] = []
    while True:
        _need_views(len(keep), "calibration")
        obj = [obj_all[dets[i].ids].astype(np.float32) for i in keep]
        img = [dets[i].image_points.astype(np.float32) for i in keep]
        rms, K, dist, rvecs, tvecs = _calibrate_mono(obj, img, size, lens, flags)
        errs = np.array([_view_rms(o, p, r, t, K, dist, lens) for o, p, r, t in zip(obj, img, rvecs, tvecs)])
        bad = _outliers(errs)
        if not bad.any():
            break
        rejected += [names[i] for i, b in zip(keep, bad) if b]
        log.warning("outlier views rejected: %s", ", ".join(names[i] for i, b in zip(keep, bad) if b))
        keep = [i for i, b in zip(keep, bad) if not b]
    cam = Camera(K=K, dist=dist, R=cv2.Rodrigues(np.asarray(rvecs[0], float))[0], t=np.ravel(tvecs[0]),
                 image_size=size, model=lens)
    report = CalibrationReport(float(rms), [names[i] for i in keep], errs.tolist(), skipped, rejected)
    return cam, report


def calibrate_stereo(spec: BoardSpec, left: list[np.ndarray], right: list[np.ndarray],
                     names: list[str] | None = None, flags: int = 0,
                     lens: str = "standard") -> tuple[Rig, CalibrationReport]:
    """Calibrate a stereo pair; the world frame is the left camera's.

    Each camera is calibrated alone first, then all parameters are refined together
    by ``stereoCalibrate`` on the views where both cameras see the same targets.
    Views where only one camera found the board enter that camera's intrinsics, which
    are then held fixed. ``lens`` is the lens model fitted to both cameras (standard,
    rational or fisheye).
    """
    _check_lens(lens)
    if len(left) != len(right):
        raise InputError(f"stereo calibration: {len(left)} left images but {len(right)} right images")
    names = names or [f"pair {i}" for i in range(len(left))]
    size_l = _image_size(left, [f"{n} (left)" for n in names])
    size_r = _image_size(right, [f"{n} (right)" for n in names])
    dl, skl = _detect_all(spec, left, [f"{n} (left)" for n in names])
    dr, skr = _detect_all(spec, right, [f"{n} (right)" for n in names])
    skipped = skl + skr
    obj_all = object_points(spec)
    pairs = []
    for i, (a, b) in enumerate(zip(dl, dr)):
        if a is None or b is None:
            continue
        common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
        if len(common) >= 6:
            pairs.append((i, obj_all[common].astype(np.float32), a.image_points[ia].astype(np.float32),
                          b.image_points[ib].astype(np.float32)))
    paired = {p[0] for p in pairs}
    singles = tuple(([obj_all[d.ids].astype(np.float32) for i, d in enumerate(ds) if d is not None and i not in paired],
                     [d.image_points.astype(np.float32) for i, d in enumerate(ds) if d is not None and i not in paired])
                    for ds in (dl, dr))
    rejected: list[str] = []
    while True:
        _need_views(len(pairs), "stereo calibration")
        obj = [p[1] for p in pairs]
        il = [p[2] for p in pairs]
        ir = [p[3] for p in pairs]
        rms, K1, d1, K2, d2, R, T, errs = _calibrate_pair(obj, il, ir, size_l, size_r, lens, flags, singles)
        bad = _outliers(errs)
        if not bad.any():
            break
        dropped = [names[p[0]] for p, b in zip(pairs, bad) if b]
        log.warning("outlier views rejected: %s", ", ".join(dropped))
        rejected += dropped
        pairs = [p for p, b in zip(pairs, bad) if not b]
    cams = {
        "left": Camera(K=K1, dist=d1, image_size=size_l, model=lens),
        "right": Camera(K=K2, dist=d2, R=R, t=T, image_size=size_r, model=lens),
    }
    report = CalibrationReport(float(rms), [names[p[0]] for p in pairs], errs.tolist(), skipped, rejected)
    return Rig(cameras=cams, rms_px=float(rms)), report
