"""calibration.json: the rig file every pcstrain command reads (see INTERFACES.md)."""
from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pcstrain.camera.model import LENS_MODELS, Camera, lens_coefficients
from pcstrain.camera.rig import Cell, Rig
from pcstrain.errors import InputError

from pcstrain.io.jsonio import write_json

log = logging.getLogger(__name__)

_DIST_NAMES = {"standard": "k1, k2, p1, p2, k3", "rational": "k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4",
               "fisheye": "k1, k2, k3, k4"}
_CELL_KEYS = ("axis_point", "axis_dir", "r_inner", "r_outer", "n_outside", "n_wall", "n_inside")
#: Two cameras whose optical centres are closer than this (mm) cannot triangulate: the
#: same images given as left and right calibrate to this.
MIN_BASELINE_MM = 1e-3


def _matrix(src: str, where: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{src}: {where} is not numeric") from None
    if arr.shape != shape:
        raise InputError(f"{src}: {where} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{src}: {where} contains NaN or Inf")
    return arr


def _camera(src: str, name: str, d: Any) -> Camera:
    where = f"cameras.{name}"
    if not isinstance(d, dict):
        raise InputError(f"{src}: {where} must be an object")
    for key in ("K", "dist", "R", "t", "image_size"):
        if key not in d:
            raise InputError(f"{src}: missing key {where}.{key}")
    K = _matrix(src, f"{where}.K", d["K"], (3, 3))
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or np.any(K[1:, 0] != 0) or K[2, 1] != 0:
        raise InputError(f"{src}: {where}.K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    model = d.get("model", "standard")
    if model not in LENS_MODELS:
        raise InputError(f"{src}: {where}.model must be one of {', '.join(LENS_MODELS)}, got {model!r}")
    try:
        dist = np.asarray(d["dist"], dtype=float).ravel()
    except (TypeError, ValueError):
        dist = np.zeros(0)
    if not min(4, LENS_MODELS[model]) <= dist.size <= LENS_MODELS[model] or not np.all(np.isfinite(dist)):
        raise InputError(f"{src}: {where}.dist must be the {LENS_MODELS[model]} coefficients of the {model} "
                         f"lens model ({_DIST_NAMES[model]})")
    R = _matrix(src, f"{where}.R", d["R"], (3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError(f"{src}: {where}.R is not a proper rotation matrix")
    t = _matrix(src, f"{where}.t", d["t"], (3,))
    size = _matrix(src, f"{where}.image_size", d["image_size"], (2,))
    if np.any(size < 1) or np.any(size != np.round(size)):
        raise InputError(f"{src}: {where}.image_size must be [width, height] in whole pixels")
    return Camera(K=K, dist=lens_coefficients(model, dist), R=R, t=t, image_size=(int(size[0]), int(size[1])),
                  model=model)


def rig_from_dict(data: Any, src: str = "calibration.json") -> Rig:
    """Validate a parsed calibration.json and build a :class:`Rig`."""
    if not isinstance(data, dict):
        raise InputError(f"{src}: top level must be a JSON object")
    units = data.get("units", "mm")
    if units != "mm":
        raise InputError(f"{src}: units must be 'mm', got {units!r}")
    cams = data.get("cameras")
    if not isinstance(cams, dict) or not cams:
        raise InputError(f"{src}: missing key cameras (an object of named cameras)")
    cameras = {name: _camera(src, name, d) for name, d in cams.items()}
    names = list(cameras)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            gap = float(np.linalg.norm(cameras[a].center - cameras[b].center))
            if gap < MIN_BASELINE_MM:
                raise InputError(f"{src}: cameras {a} and {b} are at the same place (baseline {gap:.2g} mm), so they "
                                 "cannot triangulate; were the same images given for both?")
    rms = data.get("rms_px")
    if rms is not None and not (isinstance(rms, (int, float)) and math.isfinite(rms)):
        raise InputError(f"{src}: rms_px must be a number")
    cell = None
    if data.get("cell") is not None:
        c = data["cell"]
        if not isinstance(c, dict):
            raise InputError(f"{src}: cell must be an object")
        for key in ("r_inner", "r_outer", "n_wall", "n_inside"):
            if key not in c:
                raise InputError(f"{src}: missing key cell.{key}")
        kwargs = {}
        for key in _CELL_KEYS:
            if key in c:
                shape = (3,) if key.startswith("axis") else ()
                val = _matrix(src, f"cell.{key}", c[key], shape)
                kwargs[key] = tuple(val.tolist()) if shape else float(val)
        try:
            cell = Cell(**kwargs)
        except InputError as exc:
            raise InputError(f"{src}: {exc}") from None
    known = {"units", "cameras", "rms_px", "cell"}
    return Rig(cameras=cameras, rms_px=None if rms is None else float(rms), cell=cell,
               extra={k: v for k, v in data.items() if k not in known})


def rig_to_dict(rig: Rig) -> dict:
    """The calibration.json object for ``rig`` (extra keys are kept)."""
    out: dict[str, Any] = {"units": "mm", "cameras": {}}
    for name, cam in rig.cameras.items():
        out["cameras"][name] = {
            "K": cam.K.tolist(), "dist": cam.dist.tolist(), "R": cam.R.tolist(),
            "t": cam.t.tolist(), "image_size": list(cam.image_size)}
        if cam.model != "standard":  # absent = standard, so older readers keep working on Brown rigs
            out["cameras"][name]["model"] = cam.model
    if rig.rms_px is not None:
        out["rms_px"] = float(rig.rms_px)
    if rig.cell is not None:
        out["cell"] = {k: (list(getattr(rig.cell, k)) if k.startswith("axis") else getattr(rig.cell, k))
                       for k in _CELL_KEYS}
    for k, v in rig.extra.items():
        out.setdefault(k, v)
    return out


#: A calibration's reprojection RMS above this (px) is warned about when it is loaded.
HIGH_RMS_PX = 1.0


def load_rig(path: str | os.PathLike) -> Rig:
    """Read and validate calibration.json.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Rig

    Raises
    ------
    InputError
        Naming the file and the key that is missing or wrong.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such calibration file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    rig = rig_from_dict(data, str(path))
    if rig.rms_px is not None and rig.rms_px > HIGH_RMS_PX:
        log.warning("%s: calibration RMS %.2f px is high (a sound calibration is well under %.1f px); "
                    "3-D results will be no better than it", path, rig.rms_px, HIGH_RMS_PX)
    return rig


def validate_rig(rig: Rig, src: str) -> Rig:
    """Check a rig made in memory by the rules :func:`load_rig` applies to a file.

    Parameters
    ----------
    rig : Rig
    src : str
        What the rig came from, named in the error message.

    Returns
    -------
    Rig
        ``rig`` as it reads back from calibration.json.

    Raises
    ------
    InputError
        A camera or the cell block that calibration.json would refuse.
    """
    return rig_from_dict(rig_to_dict(rig), src)


def save_rig(rig: Rig, path: str | os.PathLike) -> None:
    """Write calibration.json atomically, after the checks every reader applies.

    Parameters
    ----------
    rig : Rig
    path : path-like

    Raises
    ------
    InputError
        When the rig would not read back (nothing unreadable is written).
    """
    data = rig_to_dict(rig)
    rig_from_dict(data, f"{path}: not written")
    write_json(data, path)
