"""Import other tools' calibrations into a :class:`~pcstrain.camera.rig.Rig`.

Supported: OpenCV FileStorage (YAML/XML from ``stereoCalibrate``: M1/D1/M2/D2/R/T
and common aliases), DICe's XML camera-system file, and VIC-3D project files
(``cal.xml`` with ``<camera id=..>cx cy fx fy skew k1 k2 k3<orientation>alpha beta
gamma tx ty tz``). The source tool's world frame is kept.
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.errors import InputError
from pcstrain.io.calibration import validate_rig


def cardan_to_matrix(alpha_deg: float, beta_deg: float, gamma_deg: float) -> np.ndarray:
    """Rotation ``Rz(gamma) @ Ry(beta) @ Rx(alpha)`` (VIC-3D / DICe world-to-camera angles)."""
    a, b, g = np.radians([alpha_deg, beta_deg, gamma_deg])
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def import_calibration(path: str | os.PathLike, image_size: tuple[int, int] | None = None) -> Rig:
    """Read a calibration written by another tool (OpenCV YAML/XML, VIC-3D, DICe); the format is
    recognised from the content.

    Parameters
    ----------
    path : path-like
    image_size : (int, int), optional
        Width, height, for formats that do not record it.

    Returns
    -------
    Rig
        Passing the checks calibration.json is read with (finite K, proper rotations,
        whole image sizes, distinct camera centres).

    Raises
    ------
    InputError
        On an unknown format, a missing key or a rig that fails the checks.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration file")
    text = path.read_text(errors="replace")
    if "DICe_xml_camera_system_file" in text:
        rig = _dice_xml(path, text)
    elif re.search(r"<camera\s+id=", text, re.IGNORECASE) and "orientation" in text.lower():
        rig = _vic3d(path, text, image_size)
    elif "opencv_storage" in text or text.lstrip().startswith("%YAML"):
        rig = _opencv(path, image_size)
    else:
        raise InputError(f"{path}: not a recognised calibration (OpenCV FileStorage, DICe XML or VIC-3D cal.xml)")
    return validate_rig(rig, str(path))


def _vic3d(path: Path, text: str, image_size) -> Rig:
    cams = {}
    for m in re.finditer(r"<camera\s+id=\"?(\d+)\"?\s*>([^<]*)<orientation>([^<]*)</orientation>", text, re.IGNORECASE):
        intr = [float(v) for v in m.group(2).split()]
        ori = [float(v) for v in m.group(3).split()]
        if len(intr) < 8 or len(ori) != 6:
            raise InputError(f"{path}: camera {m.group(1)} needs 8 intrinsics (cx cy fx fy skew k1 k2 k3) and 6 orientation values")
        cx, cy, fx, fy, skew, k1, k2, k3 = intr[:8]
        cams[f"cam{m.group(1)}"] = (np.array([[fx, skew, cx], [0, fy, cy], [0, 0, 1]]), [k1, k2, 0.0, 0.0, k3],
                                    cardan_to_matrix(*ori[:3]), np.array(ori[3:]))
    if len(cams) < 1:
        raise InputError(f"{path}: no <camera> entries found")
    if image_size is None:
        mask = re.search(r"<polygonmask[^>]*width=\"(\d+)\"[^>]*height=\"(\d+)\"", text, re.IGNORECASE)
        if not mask:
            raise InputError(f"{path}: image size not in the file; give it with `image_size` WIDTHxHEIGHT")
        image_size = (int(mask.group(1)), int(mask.group(2)))
    return Rig({name: Camera(K=K, dist=d, R=R, t=t, image_size=image_size) for name, (K, d, R, t) in cams.items()},
               extra={"imported_from": f"VIC-3D {path.name}"})


def _dice_xml(path: Path, text: str) -> Rig:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"{path}: malformed XML ({exc})") from None
    params = {p.get("name"): p.get("value") for p in root.findall("Parameter")}
    relative = str(params.get("extrinsics_relative_camera_to_camera", "false")).lower() == "true"
    cams = {}
    for lst in root.findall("ParameterList"):
        name = lst.get("name", "")
        if not name.upper().startswith("CAMERA"):
            continue
        p = {q.get("name"): q.get("value") for q in lst.findall("Parameter")}
        g = lambda k: float(p.get(k, 0.0) or 0.0)  # noqa: E731 - DICe omits zero values
        model = p.get("LENS_DISTORTION_MODEL", "OPENCV_LENS_DISTORTION")
        if model not in ("OPENCV_LENS_DISTORTION", "NO_LENS_DISTORTION", "K1R2_K2R4_K3R6"):
            raise InputError(f"{path}: {name}: lens model {model} is not the Brown model pcstrain uses")
        hw = re.findall(r"\d+", p.get("IMAGE_HEIGHT_WIDTH", ""))
        if len(hw) != 2:
            raise InputError(f"{path}: {name}: missing IMAGE_HEIGHT_WIDTH")
        rot = lst.find("ParameterList[@name='rotation_3x3_matrix']")
        if rot is not None:
            R = np.array([[float(v) for v in re.findall(r"[-+0-9.eE]+", q.get("value"))] for q in rot.findall("Parameter")])
        else:
            R = cardan_to_matrix(g("ALPHA"), g("BETA"), g("GAMMA"))
        K = np.array([[g("FX"), g("FS"), g("CX")], [0, g("FY"), g("CY")], [0, 0, 1]])
        dist = [g("K1"), g("K2"), g("P1"), g("P2"), g("K3")]
        cams[p.get("CAMERA_ID") or name.lower().replace(" ", "")] = Camera(
            K=K, dist=dist, R=R, t=[g("TX"), g("TY"), g("TZ")], image_size=(int(hw[1]), int(hw[0])))
    if not cams:
        raise InputError(f"{path}: no CAMERA entries")
    if relative:
        # The second camera's extrinsics are relative to the first: compose to world-to-camera.
        names = list(cams)
        c0, c1 = cams[names[0]], cams[names[1]]
        c1.R, c1.t = c1.R @ c0.R, c1.R @ c0.t + c1.t
    return Rig(cams, extra={"imported_from": f"DICe {path.name}"})


def _opencv(path: Path, image_size) -> Rig:
    import cv2  # only this format needs OpenCV (a VIC-3D or DICe import stays quick)

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise InputError(f"{path}: OpenCV cannot open this FileStorage file")

    def mat(*names):
        for n in names:
            node = fs.getNode(n)
            if not node.empty():
                m = node.mat()
                return np.asarray(m, float) if m is not None else None
        return None

    K1, D1 = mat("M1", "K1", "cameraMatrix1", "camera_matrix_1"), mat("D1", "distCoeffs1", "dist_coeffs_1")
    K2, D2 = mat("M2", "K2", "cameraMatrix2", "camera_matrix_2"), mat("D2", "distCoeffs2", "dist_coeffs_2")
    R, T = mat("R"), mat("T")
    size = mat("imageSize", "image_size")
    if size is None:
        w = fs.getNode("image_width")
        h = fs.getNode("image_height")
        if not w.empty() and not h.empty():
            size = np.array([w.real(), h.real()])
    fs.release()
    for val, key in ((K1, "M1"), (D1, "D1"), (K2, "M2"), (D2, "D2"), (R, "R"), (T, "T")):
        if val is None:
            raise InputError(f"{path}: missing key {key} (stereoCalibrate's camera matrices, distortions, R and T)")
    if image_size is None:
        if size is None:
            raise InputError(f"{path}: image size not in the file; give it with `image_size` WIDTHxHEIGHT")
        image_size = tuple(int(v) for v in np.ravel(size)[:2])
    d1, d2 = np.ravel(D1), np.ravel(D2)
    cams = {"left": Camera(K=K1, image_size=image_size, **_opencv_lens(path, d1)),
            "right": Camera(K=K2, R=R, t=np.ravel(T), image_size=image_size, **_opencv_lens(path, d2))}
    return Rig(cams, extra={"imported_from": f"OpenCV {path.name}"})


def _opencv_lens(path: Path, d: np.ndarray) -> dict:
    """OpenCV's distortion vector as a lens model: 4/5 terms Brown, 8/12/14 rational (tilt must be zero).

    A 4-term vector is read as Brown (k1, k2, p1, p2), as OpenCV's calibrateCamera writes it;
    fisheye files carry no marker of their own, so a fisheye rig is written by pcstrain itself.
    """
    if d.size <= 5 or not np.any(d[5:]):
        return {"dist": d[:5], "model": "standard"}
    if d.size in (8, 12, 14) and not np.any(d[12:]):
        return {"dist": d[:12], "model": "rational"}
    raise InputError(f"{path}: {d.size} distortion coefficients with a tilted sensor (tauX, tauY) are not supported"
                     if d.size == 14 else f"{path}: {d.size} distortion coefficients is not an OpenCV lens model")
