"""Calibration from a target sheet wrapped around a cylindrical cell wall (triaxial paper).

Each target's 3-D position follows from its place on the printed sheet and the
sheet's radius: target (col, row) sits at theta = theta0 + col * pitch_s / radius,
z = z0 + row * pitch_z, i.e. (radius cos theta, radius sin theta, z), in the cell's
frame (Z along the axis, origin on it). Each camera is calibrated from one image
by DLT + refinement (:mod:`pcstrain.camera.dlt`); dot centroids are then corrected
for the perspective bias of circles (the centroid of a projected disc is not the
projection of its centre) and the camera refitted.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pcstrain.camera.corners import refine_corners
from pcstrain.camera.dlt import DEFAULT_DIST_TERMS, TargetFit, calibrate_from_targets, refine_camera
from pcstrain.camera.model import Camera
from pcstrain.errors import InputError
from pcstrain.imaging.blobs import detect_dots
from pcstrain.imaging.grid import label_grid

#: A blob is a marker when its area exceeds the median dot area by this factor ...
MARKER_AREA_RATIO = 1.8
#: ... and labelled dots must number at least this many for a calibration.
MIN_TARGETS = 12
#: Outline samples used to compute the projected centroid of a dot.
_OUTLINE = 48


@dataclass(frozen=True)
class Marker:
    col: int
    row: int
    diameter_mm: float


@dataclass(frozen=True)
class SheetSpec:
    """A printed target sheet wrapped on a cylinder (see INTERFACES.md, sheet.json)."""

    kind: str
    radius_mm: float
    theta0_deg: float
    z0_mm: float
    pitch_s_mm: float
    pitch_z_mm: float
    cols: int
    rows: int
    dot_diameter_mm: float = 0.0
    markers: tuple[Marker, ...] = field(default_factory=tuple)
    marker_mm: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def position(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """World points (N, 3) of sheet coordinates (a along the arc, b along Z) in mm."""
        theta = math.radians(self.theta0_deg) + np.asarray(a, float) / self.radius_mm
        return np.column_stack([self.radius_mm * np.cos(theta), self.radius_mm * np.sin(theta),
                                self.z0_mm + np.asarray(b, float)])

    def target_coords(self, col: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sheet coordinates (a, b) of dot targets."""
        return np.asarray(col) * self.pitch_s_mm, np.asarray(row) * self.pitch_z_mm

    def dot_diameter(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        d = np.full(np.shape(col), self.dot_diameter_mm, float)
        for m in self.markers:
            d[(np.asarray(col) == m.col) & (np.asarray(row) == m.row)] = m.diameter_mm
        return d

    def charuco_board(self) -> "cv2.aruco.CharucoBoard":
        try:
            dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        except AttributeError:
            raise InputError(f"sheet: unknown ArUco dictionary {self.dictionary!r}") from None
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.pitch_s_mm, self.marker_mm, dic)


def load_sheet(path: str | os.PathLike) -> SheetSpec:
    """Read sheet.json (the dot sheet on the cell wall).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    SheetSpec

    Raises
    ------
    InputError
        On a missing or malformed key, named.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such sheet file") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(d, dict):
        raise InputError(f"{path}: top level must be a JSON object")
    return sheet_from_dict(d, str(path))


def sheet_from_dict(d: dict, src: str = "sheet.json") -> SheetSpec:
    kind = d.get("kind", "dots")
    if kind not in ("dots", "charuco"):
        raise InputError(f"{src}: kind must be 'dots' or 'charuco', got {kind!r}")
    if kind == "charuco":
        keys = {"radius_mm": float, "theta0_deg": float, "z0_mm": float, "square_mm": float,
                "marker_mm": float, "squares_x": int, "squares_y": int}
    else:
        keys = {"radius_mm": float, "theta0_deg": float, "z0_mm": float, "pitch_s_mm": float,
                "pitch_z_mm": float, "cols": int, "rows": int, "dot_diameter_mm": float}
    vals = {}
    for key, typ in keys.items():
        if key not in d:
            raise InputError(f"{src}: missing key {key}")
        try:
            vals[key] = typ(d[key])
        except (TypeError, ValueError):
            raise InputError(f"{src}: {key} must be a number, got {d[key]!r}") from None
        if not math.isfinite(vals[key]) or (key not in ("theta0_deg", "z0_mm") and vals[key] <= 0):
            raise InputError(f"{src}: {key} must be a positive number, got {d[key]!r}")
    if kind == "charuco":
        return SheetSpec("charuco", vals["radius_mm"], vals["theta0_deg"], vals["z0_mm"], vals["square_mm"],
                         vals["square_mm"], vals["squares_x"], vals["squares_y"], marker_mm=vals["marker_mm"],
                         dictionary=str(d.get("dictionary", "DICT_5X5_100")))
    markers = []
    for k, m in enumerate(d.get("markers", [])):
        try:
            markers.append(Marker(int(m["col"]), int(m["row"]), float(m["diameter_mm"])))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{src}: markers[{k}] needs integer col, row and a diameter_mm") from None
    if len(markers) < 2:
        raise InputError(f"{src}: a dot sheet needs at least 2 markers (3 not in a line is safest) to fix its labelling")
    return SheetSpec("dots", vals["radius_mm"], vals["theta0_deg"], vals["z0_mm"], vals["pitch_s_mm"],
                     vals["pitch_z_mm"], vals["cols"], vals["rows"], vals["dot_diameter_mm"], tuple(markers))


@dataclass
class SheetDetection:
    """Targets found in one image: sheet coordinates (a, b) in mm, pixels, dot diameters, and how many
    dots were found but left unlabelled (incoherent with their neighbours, or off the sheet)."""

    ab: np.ndarray
    uv: np.ndarray
    diameters: np.ndarray | None
    dropped: int = 0

    @property
    def n(self) -> int:
        return len(self.uv)


_SYMMETRIES = [np.array(m) for m in (((1, 0), (0, 1)), ((-1, 0), (0, -1)), ((0, -1), (1, 0)), ((0, 1), (-1, 0)),
                                     ((1, 0), (0, -1)), ((-1, 0), (0, 1)), ((0, 1), (1, 0)), ((0, -1), (-1, 0)))]


def _label_dots(spec: SheetSpec, uv: np.ndarray, areas: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Absolute (col, row) for each dot, from relative grid labels and the markers."""
    is_marker = areas > MARKER_AREA_RATIO * np.median(areas)
    if is_marker.sum() < 2:
        raise InputError(f"{name}: found {int(is_marker.sum())} marker dots, need at least 2 to label the sheet")
    seed = int(np.flatnonzero(is_marker)[0])
    rel, reached = label_grid(uv, seed)
    seen = np.flatnonzero(is_marker & reached)
    known = {(m.col, m.row) for m in spec.markers}
    best, best_score, ties = None, -1, 0
    for S in _SYMMETRIES:
        for m in spec.markers:
            offset = np.array([m.col, m.row]) - S @ rel[seed]
            mapped = rel[seen] @ S.T + offset
            score = sum((int(c), int(r)) in known for c, r in mapped)
            if score > best_score:
                best, best_score, ties = (S, offset), score, 1
            elif score == best_score:
                ties += 1
    if best_score < len(seen) or best_score < 2:
        raise InputError(f"{name}: the {len(seen)} marker dots found do not match the sheet's marker layout")
    if ties > 1:
        raise InputError(f"{name}: the visible markers do not fix the sheet's orientation (symmetric layout)")
    S, offset = best
    cr = rel @ S.T + offset
    inside = reached & (cr[:, 0] >= 0) & (cr[:, 0] < spec.cols) & (cr[:, 1] >= 0) & (cr[:, 1] < spec.rows)
    return cr, inside


def detect_sheet(spec: SheetSpec, image: np.ndarray, name: str = "image") -> SheetDetection:
    """Find and label the sheet's targets in a grey image."""
    if spec.kind == "charuco":
        u8 = np.clip(np.round(image), 0, 255).astype(np.uint8) if image.dtype != np.uint8 else image
        board = spec.charuco_board()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(u8)
        if ids is None or len(ids) < MIN_TARGETS:
            raise InputError(f"{name}: ChArUco sheet not found ({0 if ids is None else len(ids)} corners)")
        obj = np.asarray(board.getChessboardCorners(), float)[np.ravel(ids)]
        uv = refine_corners(image, np.asarray(corners, float).reshape(-1, 2), sigma=1.5)
        # The printed page's y runs down, i.e. towards -Z on the wall.
        ab = np.column_stack([obj[:, 0], spec.rows * spec.pitch_z_mm - obj[:, 1]])
        return SheetDetection(ab, uv, None)
    blobs = detect_dots(image)
    if len(blobs.areas) < MIN_TARGETS:
        raise InputError(f"{name}: found {len(blobs.areas)} dots, need at least {MIN_TARGETS}")
    cr, ok = _label_dots(spec, blobs.centroids, blobs.areas, name)
    cr = cr[ok]
    a, b = spec.target_coords(cr[:, 0], cr[:, 1])
    return SheetDetection(np.column_stack([a, b]), blobs.centroids[ok], spec.dot_diameter(cr[:, 0], cr[:, 1]),
                          int(np.sum(~ok)))


def projected_dot_bias(camera: Camera, spec: SheetSpec, ab: np.ndarray, diameters: np.ndarray) -> np.ndarray:
    """Image centroid of each projected disc minus the projection of its centre (N, 2), px."""
    return projected_disc_bias(camera, spec.position, ab, diameters)


def projected_disc_bias(camera: Camera, position, ab: np.ndarray, diameters: np.ndarray) -> np.ndarray:
    """Image centroid of each projected disc minus the projection of its centre (N, 2), px.

    Parameters
    ----------
    camera : Camera
        The camera, with the target surface in its world frame.
    position : callable
        ``position(a, b)`` -> world points (N, 3) of surface coordinates in mm.
    ab : (N, 2) array
        Disc centres in surface coordinates, mm.
    diameters : (N,) array
        Disc diameters, mm.
    """
    phi = np.linspace(0, 2 * np.pi, _OUTLINE, endpoint=False)
    r = np.asarray(diameters, float).reshape(-1, 1) / 2
    a = ab[:, :1] + r * np.cos(phi)
    b = ab[:, 1:] + r * np.sin(phi)
    outline = camera.project(position(a.ravel(), b.ravel())).reshape(len(ab), _OUTLINE, 2)
    x, y = outline[..., 0], outline[..., 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * yn - xn * y
    area = cross.sum(axis=1) / 2
    cx = ((x + xn) * cross).sum(axis=1) / (6 * area)
    cy = ((y + yn) * cross).sum(axis=1) / (6 * area)
    centre = camera.project(position(ab[:, 0], ab[:, 1]))
    return np.column_stack([cx, cy]) - centre


def calibrate_sheet_image(spec: SheetSpec, image: np.ndarray, name: str = "image",
                          dist_terms=DEFAULT_DIST_TERMS, bias_iterations: int = 2) -> tuple[TargetFit, SheetDetection]:
    """Calibrate one camera from one image of the dot sheet wrapped on the cell wall.

    Parameters
    ----------
    spec : SheetSpec
    image : (H, W) ndarray
    name : str
        For messages.
    dist_terms : tuple of bool
        Which of k1, k2, p1, p2, k3 to fit.
    bias_iterations : int
        Rounds of correcting the projected-disc centre bias.

    Returns
    -------
    fit : TargetFit
    detection : SheetDetection

    Raises
    ------
    InputError
        When the sheet's dots are not found or labelled.
    """
    det = detect_sheet(spec, image, name)
    if det.n < MIN_TARGETS:
        raise InputError(f"{name}: only {det.n} sheet targets labelled, need at least {MIN_TARGETS}")
    X = spec.position(det.ab[:, 0], det.ab[:, 1])
    h, w = image.shape[:2]
    try:
        fit = calibrate_from_targets(X, det.uv, (w, h), dist_terms=dist_terms)
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    if det.diameters is not None:
        for _ in range(bias_iterations):
            bias = projected_dot_bias(fit.camera, spec, det.ab, det.diameters)
            fit = refine_camera(X, det.uv - bias, fit.camera, dist_terms=dist_terms)
    return fit, det
