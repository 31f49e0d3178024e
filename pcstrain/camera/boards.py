"""Board calibration: chessboard, circle grids, ChArUco and marker-dot plates.

Detection gives, per view, the board's object points and their image points; the
calibration rejects outlier views by their reprojection error and reports every
view's error, the rejected list and the final RMS.
"""
from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from pcstrain._cores import usable_cores
from pcstrain.camera.corners import corner_sigma, refine_corners_inside
from pcstrain.camera.markerdots import PlateNotFound, detect_plate
from pcstrain.camera.model import LENS_MODELS, Camera
from pcstrain.camera.rig import Rig
from pcstrain.errors import InputError
from pcstrain._limits import relative_limit

log = logging.getLogger(__name__)

#: Fewest good views a calibration accepts (each view gives 8 constraints minus 6 pose).
MIN_VIEWS = 4
#: A lens model more uncertain than this (px, 1 sigma) anywhere on the image's border is warned about.
BORDER_SIGMA_PX = 0.25
#: A view is an outlier when its RMS exceeds this many times the median view RMS ...
OUTLIER_FACTOR = 3.0
#: ... and is also above this absolute floor in pixels (tiny errors are never outliers).
OUTLIER_FLOOR_PX = 0.2

_KINDS = ("chessboard", "circles", "acircles", "charuco", "markerdots")


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board.

    ``cols`` x ``rows`` are inner corners for a chessboard (OpenCV's pattern size),
    dots for circle grids, and squares for ChArUco; for a marker-dot plate they are
    NX and NY, the grid steps from the origin marker to the +x and +y markers (the
    plate's extent is not needed). ``pitch`` is the square size or dot spacing in mm.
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
        least = 1 if self.kind == "markerdots" else 2
        if self.cols < least or self.rows < least or not self.pitch > 0:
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
    """Parse a board description.

    Parameters
    ----------
    text : str
        ``chessboard:COLS:ROWS:SQUARE_MM``, ``circles:COLS:ROWS:PITCH_MM``,
        ``acircles:COLS:ROWS:PITCH_MM``, ``charuco:COLS:ROWS:SQUARE_MM:MARKER_MM[:DICT]``
        or ``markerdots:PITCH_MM:NX:NY[:DOT_MM]``.

    Returns
    -------
    BoardSpec

    Raises
    ------
    InputError
        On an unknown kind or a malformed field.
    """
    parts = text.split(":")
    kind = parts[0].lower()
    if kind == "markerdots":
        try:
            if len(parts) not in (4, 5):
                raise ValueError
            pitch, nx, ny = float(parts[1]), int(parts[2]), int(parts[3])
            dot = float(parts[4]) if len(parts) > 4 else 0.0
        except ValueError:
            raise InputError(f"board {text!r}: expected markerdots:PITCH_MM:NX:NY[:DOT_MM] "
                             "(NX, NY whole grid steps)") from None
        return BoardSpec(kind, nx, ny, pitch, dot_diameter=dot)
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


#: Marker-dot ids encode grid steps (i, j) from the origin marker as (i + _ID_HALF) * 2 * _ID_HALF + j + _ID_HALF.
_ID_HALF = 1 << 10


def grid_ids(ij: np.ndarray) -> np.ndarray:
    """Target ids of marker-dot grid labels (N, 2) (steps from the origin marker)."""
    ij = np.asarray(ij, np.int64).reshape(-1, 2)
    return (ij[:, 0] + _ID_HALF) * (2 * _ID_HALF) + ij[:, 1] + _ID_HALF


def target_points(spec: BoardSpec, ids: np.ndarray) -> np.ndarray:
    """Board coordinates (N, 3) in mm of detected target ids."""
    ids = np.asarray(ids, np.int64)
    if spec.kind == "markerdots":
        i, j = ids // (2 * _ID_HALF) - _ID_HALF, ids % (2 * _ID_HALF) - _ID_HALF
        return np.column_stack([i * spec.pitch, j * spec.pitch, np.zeros(len(ids))]).astype(float)
    return object_points(spec)[ids]


def object_points(spec: BoardSpec) -> np.ndarray:
    """Board targets (N, 3) in mm, in the order the detector reports them."""
    if spec.kind == "markerdots":
        raise ValueError("a marker-dot plate has no fixed target list; use target_points(spec, ids)")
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
    """Targets found in one image: their ids (see :func:`target_points`), pixels, and for
    marker-dot plates each dot's ink area in px (for the perspective bias of its centre) and
    how many dots were found but left unlabelled (incoherent with their neighbours, or ambiguous)."""

    ids: np.ndarray
    image_points: np.ndarray
    areas: np.ndarray | None = None
    dropped: int = 0


class BoardNotFound(Exception):
    """No board in an image; the message says what was expected and what was found."""


def detect(spec: BoardSpec, image: np.ndarray) -> Detection | None:
    """Find the board in an 8-bit grey image.

    Parameters
    ----------
    spec : BoardSpec
    image : (H, W) uint8 ndarray

    Returns
    -------
    Detection or None
        None when the board is not found.
    """
    try:
        return find_board(spec, image)
    except BoardNotFound:
        return None


def find_board(spec: BoardSpec, image: np.ndarray) -> Detection:
    """Find the board in an 8-bit grey image.

    Raises
    ------
    BoardNotFound
        Saying what was expected and what was found (corners, dots, markers).
    """
    n_all = spec.cols * spec.rows
    if spec.kind == "markerdots":
        try:
            plate = detect_plate(image, spec.cols, spec.rows)
        except PlateNotFound as exc:
            raise BoardNotFound(f"expected a marker-dot plate (3 hollow markers and dots), {exc}") from None
        return Detection(grid_ids(plate.ij), plate.centres, plate.areas, plate.dropped)
    if spec.kind == "chessboard":
        # No CALIB_CB_ACCURACY: its refinement costs ~3x the search and refine_corners replaces it anyway.
        flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCornersSB(image, (spec.cols, spec.rows), flags=flags)
        if not ok:  # the classic detector copes better with some blur and glare
            classic = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            ok, corners = cv2.findChessboardCorners(image, (spec.cols, spec.rows), flags=classic)
        if not ok:
            raise BoardNotFound(f"expected {spec.cols}x{spec.rows} inner corners, found no complete grid of them")
        pts = np.asarray(corners, float).reshape(-1, 2)
        pts = _orient_chessboard(image, pts, spec.cols, spec.rows)
        pts, keep = refine_corners_inside(image, pts, corner_sigma(pts, spec.cols, spec.rows))
        return Detection(np.flatnonzero(keep), pts[keep])
    if spec.kind in ("circles", "acircles"):
        flag = cv2.CALIB_CB_SYMMETRIC_GRID if spec.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        params = cv2.SimpleBlobDetector_Params()
        params.maxArea = image.size / 4
        params.minArea = 8
        detector = cv2.SimpleBlobDetector_create(params)
        ok, centres = cv2.findCirclesGrid(image, (spec.cols, spec.rows), flags=flag, blobDetector=detector)
        if not ok:
            raise BoardNotFound(f"expected {spec.cols}x{spec.rows} dots in a grid, found {len(detector.detect(image))} "
                                "dots but not that grid")
        return Detection(np.arange(n_all), np.asarray(centres, float).reshape(-1, 2))
    board = spec.charuco_board()
    corners, ids, marker_corners, _ = cv2.aruco.CharucoDetector(board).detectBoard(image)
    if ids is None or len(ids) < 6:
        raise BoardNotFound(f"expected ChArUco corners (at least 6 of {(spec.cols - 1) * (spec.rows - 1)}), found "
                            f"{0 if ids is None else len(ids)} from {len(marker_corners or ())} markers")
    pts = np.asarray(corners, float).reshape(-1, 2)
    # Square size in pixels from the detected markers' sides sets the blur scale.
    side = np.median([np.linalg.norm(np.diff(np.asarray(m).reshape(-1, 2), axis=0), axis=1).mean() for m in marker_corners])
    sigma = float(np.clip(0.12 * side * spec.pitch / spec.marker, 1.0, 3.0))
    pts, keep = refine_corners_inside(image, pts, sigma)
    return Detection(np.asarray(ids, int).ravel()[keep], pts[keep])


def symmetric_labellings(spec: BoardSpec) -> list[np.ndarray]:
    """Id permutations under which a detector may label a symmetric board (identity first).

    A symmetric circle grid and an even-sized chessboard map onto themselves under
    a half turn (a square one under quarter turns too), so a detection's order may
    be any of these; the rig calibration picks, per view and camera, the one that
    agrees with the other cameras.
    """
    if spec.kind not in ("circles", "chessboard") or (spec.kind == "chessboard" and (spec.cols + spec.rows) % 2):
        return []
    n = spec.cols * spec.rows
    out = [np.arange(n), np.arange(n)[::-1].copy()]
    if spec.cols == spec.rows:
        j, i = np.divmod(np.arange(n), spec.cols)
        quarter = (spec.cols - 1 - i) * spec.cols + j
        out += [quarter, quarter[::-1].copy()]
    return out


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
    #: Camera pair "a-b" -> view name -> distance (px) of each board point b saw to the
    #: epipolar line of its match in a.
    epipolar: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    #: Stage ("detection", "initial estimates", "bundle adjustment") -> (wall, process CPU) seconds it took.
    seconds: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: Image name -> (dots left unlabelled, dots found) where a marker-dot plate's view left some out.
    dropped: dict[str, tuple[int, int]] = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"{name}: {err:.3f} px" for name, err in zip(self.view_names, self.view_rms_px)]
        if self.skipped:
            out.append(f"board not found (skipped): {', '.join(self.skipped)}")
        if self.rejected:
            out.append(f"outlier views rejected: {', '.join(self.rejected)}")
        if self.dropped:
            out.append("dots found but left unlabelled (incoherent with their neighbours, or ambiguous): "
                       + ", ".join(f"{name} {n} of {found}" for name, (n, found) in self.dropped.items()))
        for pair, views in self.epipolar.items():
            d = np.concatenate(list(views.values()))
            worst = max(views, key=lambda v: views[v].max())
            out.append(f"epipolar error {pair}: RMS {np.sqrt(np.mean(d ** 2)):.3f} px, 95 % {np.percentile(d, 95):.3f} px, "
                       f"max {d.max():.3f} px ({worst}) over {len(d)} points in {len(views)} views")
        out.append(f"RMS reprojection error {self.rms_px:.4f} px over {len(self.view_names)} views")
        return out


class _Stopwatch:
    """Wall and process CPU seconds of consecutive stages."""

    def __init__(self) -> None:
        self.seconds: dict[str, tuple[float, float]] = {}
        self._start = (time.perf_counter(), time.process_time())

    def lap(self, stage: str) -> None:
        now = (time.perf_counter(), time.process_time())
        self.seconds[stage] = (now[0] - self._start[0], now[1] - self._start[1])
        self._start = now


def _outliers(errors: np.ndarray) -> np.ndarray:
    return errors > relative_limit(errors, OUTLIER_FACTOR, OUTLIER_FLOOR_PX)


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
    """One camera's (rms, K, dist, rvecs, tvecs) by OpenCV's calibration for ``lens``; of ``flags``
    (``cv2.calibrateCamera``'s) the fisheye model takes ``CALIB_FIX_K3`` only."""
    if lens == "fisheye":
        fix = cv2.fisheye.CALIB_FIX_K3 if flags & cv2.CALIB_FIX_K3 else 0
        rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
            [o.reshape(-1, 1, 3).astype(np.float64) for o in obj], [p.reshape(-1, 1, 2).astype(np.float64) for p in img],
            size, None, None, flags=_FISHEYE_FLAGS | fix, criteria=_CRITERIA)
    else:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None, flags=flags | _LENS_FLAGS[lens])
    return rms, K, np.ravel(dist)[:LENS_MODELS[lens]], rvecs, tvecs


def _detect_all(spec: BoardSpec, images: list[np.ndarray], names: list[str]) -> tuple[list, dict[str, str]]:
    """Detections (None where not found) and, for each image without a board, why.

    Views are detected in a thread per core: OpenCV and the detection's numba kernels
    release the GIL, so the threads run in parallel.
    """
    def one(img):
        try:
            return find_board(spec, img), None
        except BoardNotFound as exc:
            return None, str(exc)

    with ThreadPoolExecutor(max_workers=max(1, min(len(images), usable_cores()))) as pool:
        found = list(pool.map(one, images))
    return [d for d, _ in found], {name: why for name, (_, why) in zip(names, found) if why is not None}


def _report_missing(missing: dict[str, str], total: int, usable: int, what: str) -> None:
    """Warn about views without a board, or refuse in one summary when too few views are left."""
    if usable < MIN_VIEWS:
        first = next(iter(missing.items()), None)
        why = f"; e.g. {first[0]}: {first[1]}" if first else ""
        raise InputError(f"{what}: only {usable} usable views of {total}, need at least {MIN_VIEWS} "
                         f"(board not found in {len(missing)}{why})")
    for name, why in missing.items():
        log.warning("%s: board not found (%s), view skipped", name, why)


def _dropped_dots(dets: list, names: list[str]) -> dict[str, tuple[int, int]]:
    """Image name -> (dots left unlabelled, dots found) of the detections that left dots out."""
    return {name: (d.dropped, len(d.ids) + d.dropped) for d, name in zip(dets, names) if d is not None and d.dropped}


def _image_size(images: list[np.ndarray], names: list[str]) -> tuple[int, int]:
    h, w = images[0].shape[:2]
    for img, name in zip(images, names):
        if img.shape[:2] != (h, w):
            raise InputError(f"{name}: image is {img.shape[1]}x{img.shape[0]}, the first is {w}x{h}")
    return w, h


def calibrate_camera(spec: BoardSpec, images: list[np.ndarray], names: list[str] | None = None,
                     flags: int = 0, lens: str = "standard") -> tuple[Camera, CalibrationReport]:
    """Calibrate one camera from views of a board (8-bit grey images).

    Parameters
    ----------
    spec : BoardSpec
    images : list of (H, W) uint8 ndarray
    names : list of str, optional
        A name per view, for the report.
    flags : int
        OpenCV calibration flags.
    lens : str
        Lens model: standard, rational or fisheye.

    Returns
    -------
    camera : Camera
        Its extrinsics are the first accepted view's (board frame to camera frame).
    report : CalibrationReport

    Raises
    ------
    InputError
        When too few views show the board.
    """
    _check_lens(lens)
    names = names or [f"view {i}" for i in range(len(images))]
    size = _image_size(images, names)
    dets, missing = _detect_all(spec, images, names)
    keep = [i for i, d in enumerate(dets) if d is not None]
    _report_missing(missing, len(images), len(keep), "calibration")
    skipped = list(missing)
    rejected: list[str] = []
    while True:
        _need_views(len(keep), "calibration")
        obj = [target_points(spec, dets[i].ids).astype(np.float32) for i in keep]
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
    report = CalibrationReport(float(rms), [names[i] for i in keep], errs.tolist(), skipped, rejected,
                               dropped=_dropped_dots(dets, names))
    return cam, report


#: A stereo fit this many times worse than either camera's own fit (and above 1 px) means the
#: left and right lists do not show the same board poses.
MISPAIR_FACTOR = 5.0


def check_pairing(rms_joint: float, rms_alone: dict[str, float]) -> None:
    """Refuse a joint calibration whose views are not one board pose seen by every camera at once.

    Each camera alone fits its views whatever they are; the joint fit holds one
    relative pose per camera for every view, which only views taken at the same
    moment obey.

    Parameters
    ----------
    rms_joint : float
        RMS reprojection error (px) of the joint (stereo or rig) fit.
    rms_alone : dict of str to float
        Each camera's RMS reprojection error (px) calibrated alone.

    Raises
    ------
    InputError
        When the joint RMS exceeds :data:`MISPAIR_FACTOR` times the worst camera's and 1 px.
    """
    if rms_joint > max(MISPAIR_FACTOR * max(rms_alone.values()), 1.0):
        alone = ", ".join(f"{v:.2f} px ({c})" for c, v in rms_alone.items())
        raise InputError(f"the cameras' views do not belong together: joint RMS {rms_joint:.1f} px against {alone} "
                         "alone; check that every list holds the same board poses in the same order")


def calibrate_stereo(spec: BoardSpec, left: list[np.ndarray], right: list[np.ndarray],
                     names: list[str] | None = None, flags: int = 0, lens: str = "standard",
                     right_names: list[str] | None = None, debug_dir=None) -> tuple[Rig, CalibrationReport]:
    """Calibrate a stereo pair; the world frame is the left camera's.

    The two-camera case of :func:`calibrate_rig` (one bundle adjustment, for every lens
    model); views where only one camera found the board enter its intrinsics.

    Parameters
    ----------
    spec : BoardSpec
    left, right : list of (H, W) uint8 ndarray
    names, right_names : list of str, optional
        Names of the views (and the left images) and of the right images.
    flags : int
        OpenCV calibration flags.
    lens : str
        standard, rational or fisheye.
    debug_dir : path-like, optional
        Where to write detection overlays.

    Returns
    -------
    rig : Rig
    report : CalibrationReport

    Raises
    ------
    InputError
        When too few views show the board in both cameras.
    """
    _check_lens(lens)
    if len(left) != len(right):
        raise InputError(f"stereo calibration: {len(left)} left images but {len(right)} right images")
    names = names or [f"pair {i}" for i in range(len(left))]
    right_names = right_names or [f"{n} (right)" for n in names]
    left_names = names if right_names != [f"{n} (right)" for n in names] else [f"{n} (left)" for n in names]
    return calibrate_rig(spec, {"left": left, "right": right}, {"left": left_names, "right": right_names},
                         flags=flags, view_names=names, debug_dir=debug_dir, lens=lens)


def calibrate_rig(spec: BoardSpec, images: dict[str, list[np.ndarray]], files: dict[str, list[str]] | None = None,
                  flags: int = 0, view_names: list[str] | None = None, debug_dir=None,
                  lens: str = "standard") -> tuple[Rig, CalibrationReport]:
    """Calibrate any number of cameras jointly from board views (one bundle adjustment).

    Parameters
    ----------
    spec : BoardSpec
        The board.
    images : dict
        Camera name -> its 8-bit grey images, one per view (the same count for every
        camera; view k of every camera was taken at the same moment). The first camera
        is the reference: the world frame is its frame.
    files : dict, optional
        Camera name -> the name of each image (used in messages).
    flags : int
        OpenCV calibration flags; ``cv2.CALIB_FIX_K3`` holds k3 at zero.
    view_names : list of str, optional
        A name per view (default: the reference camera's file names).
    debug_dir : path, optional
        Folder to write each image with its detected, labelled targets drawn.
    lens : str
        Lens model of every camera: standard, rational or fisheye (its starting values
        come from OpenCV's calibration of each camera alone for that model).

    Returns
    -------
    Rig, CalibrationReport
        ``rig.extra`` holds ``views_used`` and ``sigma`` (standard deviations in each camera's keys).

    Raises
    ------
    InputError
        Too few usable views for a camera, a camera sharing no view with the others, image sizes that differ.
    """
    _check_lens(lens)
    cams = list(images)
    n_views = {len(v) for v in images.values()}
    if len(n_views) != 1:
        raise InputError("rig calibration: the cameras have different numbers of images: "
                         + ", ".join(f"{c} {len(images[c])}" for c in cams))
    nv = n_views.pop()
    files = files or {c: [f"{c} view {k}" for k in range(nv)] for c in cams}
    view_names = view_names or list(files[cams[0]])
    sizes = {c: _image_size(images[c], files[c]) for c in cams}
    clock = _Stopwatch()
    dets, skipped = {}, []
    for c in cams:
        dets[c], missing = _detect_all(spec, images[c], files[c])
        _report_missing(missing, nv, sum(d is not None for d in dets[c]), f"camera {c}")
        skipped += list(missing)
    clock.lap("detection")
    if debug_dir is not None:
        _draw_detections(spec, images, files, dets, debug_dir)
    rig, report = calibrate_detections(spec, dets, sizes, files, flags, view_names, lens)
    report.skipped = skipped
    report.seconds = {**clock.seconds, **report.seconds}
    return rig, report


def calibrate_detections(spec: BoardSpec, dets: dict[str, list], sizes: dict[str, tuple[int, int]],
                         files: dict[str, list[str]], flags: int = 0,
                         view_names: list[str] | None = None, lens: str = "standard") -> tuple[Rig, CalibrationReport]:
    """The bundle adjustment behind :func:`calibrate_rig`, from detections (``None`` where a camera
    did not see the board); every camera must have at least :data:`MIN_VIEWS` detections."""
    from pcstrain.camera.bundle import Observations, adjust, border_sigma_px, parameter_sigma

    cams = list(dets)
    nv = len(dets[cams[0]])
    view_names = view_names or list(files[cams[0]])
    fix_k3 = bool(flags & cv2.CALIB_FIX_K3)
    clock = _Stopwatch()
    init = {c: _calibrate_alone(spec, dets[c], sizes[c], flags, c, lens) for c in cams}
    alternatives = symmetric_labellings(spec)
    if len(alternatives) > 1:
        _resolve_symmetry(spec, cams, dets, init, alternatives, lens)
    rel = _relative_poses(cams, init)
    view_poses = {}
    for v in range(nv):
        seen = [c for c in cams if v in init[c][2]]
        if seen:
            R_cv, t_cv = init[seen[0]][2][v]
            R_c, t_c = rel[seen[0]]
            view_poses[v] = (R_c.T @ R_cv, R_c.T @ (t_cv - t_c))
    start = [Camera(K=init[c][0], dist=init[c][1], R=rel[c][0], t=rel[c][1], image_size=sizes[c], model=lens)
             for c in cams]
    clock.lap("initial estimates")
    use = {(c, v) for c in cams for v in range(nv) if dets[c][v] is not None and v in view_poses}
    rejected: list[str] = []
    bias = {}
    diameter = spec.dot_diameter if spec.kind == "markerdots" and spec.dot_diameter > 0 else None
    for rounds in range(4 * len(cams) + 3):
        keys = sorted(use, key=lambda k: (cams.index(k[0]), k[1]))
        obs = Observations(np.concatenate([np.full(len(dets[c][v].ids), cams.index(c)) for c, v in keys]),
                           np.concatenate([np.full(len(dets[c][v].ids), v) for c, v in keys]),
                           np.concatenate([target_points(spec, dets[c][v].ids) for c, v in keys]),
                           np.concatenate([dets[c][v].image_points - bias.get((c, v), 0.0) for c, v in keys]))
        sol = adjust(obs, start, {v: view_poses[v] for v in sorted({k[1] for k in use})},
                     fix=("k3",) if fix_k3 else ())
        per = {k: sol.rms((obs.camera == cams.index(k[0])) & (obs.view == k[1])) for k in keys}
        errs = np.array(list(per.values()))
        # One at a time, worst first: a bad image also pulls its view's pose away from the other cameras.
        bad = [list(per)[int(np.argmax(errs))]] if _outliers(errs).any() else []
        start, view_poses = sol.cameras, dict(sol.view_poses)
        if bad:
            names = [files[c][v] for c, v in bad]
            log.warning("outlier views rejected: %s", ", ".join(names))
            rejected += names
            use -= set(bad)
            for c in cams:
                if sum(1 for k in use if k[0] == c) < MIN_VIEWS:
                    raise InputError(f"camera {c}: only {sum(1 for k in use if k[0] == c)} views left after "
                                     f"rejecting outliers, need at least {MIN_VIEWS}")
            continue
        if bias or spec.kind != "markerdots" or any(dets[c][v].areas is None for c, v in keys):
            break
        # Dot centres are the centroids of the projected discs, not the projected centres: remove
        # that bias with the current solution (twice: it barely moves the solution).
        if diameter is None:
            diameter = _dot_diameter(spec, sol, dets, keys, cams)
        bias = _dot_bias(spec, sol, dets, keys, cams, diameter)
    check_pairing(sol.rms(), {c: init[c][3] for c in cams})
    used_views = sorted({v for _, v in use})
    sigma = parameter_sigma(sol)
    border = dict(zip(cams, border_sigma_px(sol)))
    for c, s in border.items():
        if not s <= BORDER_SIGMA_PX:
            log.warning("camera %s: the %s lens model is uncertain by %s at the image's border (boards do not "
                        "constrain its distortion there): take views reaching into the corners, or a simpler model",
                        c, lens, f"{s:.2f} px" if np.isfinite(s) else "more than its covariance can bound")
    rig = Rig(cameras=dict(zip(cams, sol.cameras)), rms_px=sol.rms())
    rig.extra["views_used"] = [view_names[v] for v in used_views]
    rig.extra["sigma"] = dict(zip(cams, sigma))
    rig.extra["border_sigma_px"] = {c: s if np.isfinite(s) else None for c, s in border.items()}  # null: unbounded
    view_rms = [sol.rms(np.isin(obs.view, [v])) for v in used_views]
    report = CalibrationReport(sol.rms(), [view_names[v] for v in used_views], view_rms, [], rejected,
                               dropped={k: n for c in cams for k, n in _dropped_dots(dets[c], files[c]).items()})
    report.epipolar = _epipolar_report(cams, sol.cameras, dets, bias, use, view_names)
    clock.lap("bundle adjustment")
    report.seconds = clock.seconds
    return rig, report


def _epipolar_report(cams, solved, dets, bias, use, view_names) -> dict[str, dict[str, np.ndarray]]:
    """Per camera pair and view, the distances of the board points both saw to their epipolar lines."""
    from pcstrain.camera.rig import epipolar_distances

    out = {}
    for ia, a in enumerate(cams):
        for ib in range(ia + 1, len(cams)):
            b = cams[ib]
            views = {}
            for v in sorted({v for c, v in use if c == a} & {v for c, v in use if c == b}):
                da, db = dets[a][v], dets[b][v]
                _, ka, kb = np.intersect1d(da.ids, db.ids, return_indices=True)
                if len(ka):
                    uv_a = (da.image_points - bias.get((a, v), 0.0))[ka]
                    uv_b = (db.image_points - bias.get((b, v), 0.0))[kb]
                    views[view_names[v]] = epipolar_distances(solved[ia], solved[ib], uv_a, uv_b)
            if views:
                out[f"{a}-{b}"] = views
    return out


def _calibrate_alone(spec: BoardSpec, dets: list, size: tuple[int, int], flags: int, name: str,
                     lens: str = "standard"):
    """One camera's intrinsics, its board pose in each view it sees (the bundle's start) and its RMS alone."""
    keep = [v for v, d in enumerate(dets) if d is not None]
    obj = [target_points(spec, dets[v].ids).astype(np.float32) for v in keep]
    img = [dets[v].image_points.astype(np.float32) for v in keep]
    try:
        rms, K, dist, rvecs, tvecs = _calibrate_mono(obj, img, size, lens, flags)
    except cv2.error as exc:
        raise InputError(f"camera {name}: calibration failed ({exc.err})") from None
    poses = {v: (cv2.Rodrigues(np.asarray(r, float))[0], np.ravel(t)) for v, r, t in zip(keep, rvecs, tvecs)}
    return K, dist, poses, float(rms)


def _board_pose(K, dist, lens: str, X: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-camera (R, t) from its targets' pixels, through any lens model (PnP on undistorted rays)."""
    xn = Camera(K=K, dist=dist, model=lens).pixels_to_normalized(uv)
    ok = np.all(np.isfinite(xn), axis=1)
    _, r, t = cv2.solvePnP(X[ok], xn[ok], np.eye(3), None)
    return cv2.Rodrigues(r)[0], np.ravel(t)


def _compose_rel(Ra, ta, Rb, tb):
    """Pose of camera b relative to camera a from both cameras' poses of one board."""
    R = Rb @ Ra.T
    return R, tb - R @ ta


def _rotation_angle(Ra, Rb) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def _consensus(cands: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """Index of the candidate relative pose that most others agree with (2 degrees, 5 % of the baseline)."""
    best, best_n = 0, -1
    for i, (Ri, ti) in enumerate(cands):
        n = sum(_rotation_angle(Ri, Rj) < 2 and np.linalg.norm(ti - tj) < 0.05 * max(np.linalg.norm(ti), 1e-9)
                for Rj, tj in cands)
        if n > best_n:
            best, best_n = i, n
    return best


def _resolve_symmetry(spec, cams, dets, init, alternatives, lens: str) -> None:
    """Relabel each camera's symmetric-board detections to agree with the view's first camera.

    A half-turned labelling in one camera gives a relative camera pose that differs
    from view to view, so the labelling whose relative pose agrees with the other
    views' is the right one.
    """
    for c in cams[1:]:
        for a in cams[:cams.index(c)]:
            shared = [v for v in init[c][2] if v in init[a][2]
                      and all(v not in init[b][2] for b in cams[:cams.index(a)])]
            if not shared:
                continue
            K, dist = init[c][:2]
            options = {}
            for v in shared:
                d = dets[c][v]
                options[v] = []
                for perm in alternatives:
                    Rcv, tcv = _board_pose(K, dist, lens, target_points(spec, perm[d.ids]), d.image_points)
                    options[v].append((perm, Rcv, tcv, _compose_rel(*init[a][2][v], Rcv, tcv)))
            cands = [o[3] for v in shared for o in options[v]]
            Rref, tref = cands[_consensus(cands)]
            for v in shared:
                costs = [_rotation_angle(o[3][0], Rref) + np.linalg.norm(o[3][1] - tref) / max(np.linalg.norm(tref), 1e-9)
                         * 57.3 for o in options[v]]
                perm, Rcv, tcv, _ = options[v][int(np.argmin(costs))]
                if perm is not alternatives[0]:
                    log.info("camera %s, view %d: symmetric board relabelled to agree with camera %s", c, v, a)
                    dets[c][v] = replace(dets[c][v], ids=perm[dets[c][v].ids])
                init[c][2][v] = (Rcv, tcv)


def _relative_poses(cams, init) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every camera's pose relative to the first, chained through the views cameras share."""
    from scipy.spatial.transform import Rotation

    rel = {cams[0]: (np.eye(3), np.zeros(3))}
    while len(rel) < len(cams):
        best = None
        for a in rel:
            for b in cams:
                if b in rel:
                    continue
                shared = [v for v in init[b][2] if v in init[a][2]]
                if shared and (best is None or len(shared) > len(best[2])):
                    best = (a, b, shared)
        if best is None:
            lost = [c for c in cams if c not in rel]
            raise InputError(f"camera {lost[0]} sees the board in no view that an already placed camera sees; "
                             "add views that both see")
        a, b, shared = best
        cands = [_compose_rel(*init[a][2][v], *init[b][2][v]) for v in shared]
        k = _consensus(cands)
        agree = [cand for cand in cands if _rotation_angle(cand[0], cands[k][0]) < 2]
        # Views taken at one moment all give one relative pose; lists that are not pairs scatter.
        if len(agree) < max(2, len(cands) // 2):
            raise InputError(f"the cameras' views do not belong together: only {len(agree)} of the {len(cands)} views "
                             f"cameras {a} and {b} share agree on their relative pose; check that every list holds "
                             "the same board poses in the same order")
        R_ab = Rotation.from_matrix(np.array([cand[0] for cand in agree])).mean().as_matrix()
        t_ab = np.median(np.array([cand[1] for cand in agree]), axis=0)
        Ra, ta = rel[a]
        rel[b] = (R_ab @ Ra, R_ab @ ta + t_ab)
    return rel


def _board_camera(sol, ci: int, v: int) -> Camera:
    """Camera ``ci`` of a solution with view ``v``'s board frame as its world frame."""
    cam = sol.cameras[ci]
    Rv, tv = sol.view_poses[v]
    return Camera(K=cam.K, dist=cam.dist, R=cam.R @ Rv, t=cam.R @ tv + cam.t, image_size=cam.image_size,
                  model=cam.model)


def _on_board(a, b):
    return np.column_stack([a, b, np.zeros_like(a)])


def _dot_diameter(spec, sol, dets, keys, cams) -> float:
    """Printed dot diameter (mm) from the dots' ink areas and the local scale of the fitted views."""
    ratios = []
    for c, v in keys:
        d = dets[c][v]
        cam = _board_camera(sol, cams.index(c), v)
        X = target_points(spec, d.ids)
        h = 0.5
        p0 = cam.project(X)
        pa = cam.project(X + [h, 0, 0])
        pb = cam.project(X + [0, h, 0])
        jac = np.abs((pa[:, 0] - p0[:, 0]) * (pb[:, 1] - p0[:, 1]) - (pa[:, 1] - p0[:, 1]) * (pb[:, 0] - p0[:, 0])) / h ** 2
        ratios.append(d.areas / (np.pi / 4 * jac))
    return float(np.sqrt(np.nanmedian(np.concatenate(ratios))))


def _dot_bias(spec, sol, dets, keys, cams, diameter: float) -> dict:
    from pcstrain.camera.sheet import projected_disc_bias

    out = {}
    for c, v in keys:
        d = dets[c][v]
        ab = target_points(spec, d.ids)[:, :2]
        out[(c, v)] = projected_disc_bias(_board_camera(sol, cams.index(c), v), _on_board, ab,
                                          np.full(len(ab), diameter))
    return out


def _draw_detections(spec, images, files, dets, folder) -> None:
    """Each image with its detected targets drawn and labelled (ids, or grid steps for marker dots)."""
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for c, imgs in images.items():
        for img, name, d in zip(imgs, files[c], dets[c]):
            out = cv2.cvtColor(np.asarray(img, np.uint8), cv2.COLOR_GRAY2BGR)
            if d is not None:
                X = target_points(spec, d.ids)
                for (x, y), P, k in zip(d.image_points, X, d.ids):
                    cv2.circle(out, (int(round(x)), int(round(y))), 4, (0, 0, 255), -1)
                    text = (f"{round(P[0] / spec.pitch)},{round(P[1] / spec.pitch)}" if spec.kind == "markerdots"
                            else str(int(k)))
                    cv2.putText(out, text, (int(x) + 5, int(y) - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 160, 0), 1)
            cv2.imwrite(str(folder / f"{c}_{Path(name).stem}.png"), out)
