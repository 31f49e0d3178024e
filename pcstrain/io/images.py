"""Image decoding: anything OpenCV reads, as a float grey image."""
from __future__ import annotations

import glob as _glob
import os
from pathlib import Path

import cv2
import numpy as np

from pcstrain.errors import InputError


def read_grey(path: str | os.PathLike, native: bool = False) -> np.ndarray:
    """Read an image as float64 grey levels in the file's own scale (8- or 16-bit).

    Colour is converted with OpenCV's luminance weights. ``native``: keep the file's
    own type (uint8, uint16, float32) instead of float64, an eighth of the memory for
    8-bit images. Raises :class:`InputError` naming the file when it is missing, empty
    or does not decode.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    raw = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(raw, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    if img is None or img.size == 0:
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img if native else img.astype(np.float64)


def read_grey_u8(path: str | os.PathLike) -> np.ndarray:
    """Read an image as 8-bit grey (for OpenCV detectors), rescaling 16-bit input."""
    img = read_grey(path)
    top = 255.0 if img.max(initial=0) <= 255 else 65535.0
    return np.clip(np.round(img * (255.0 / top)), 0, 255).astype(np.uint8)


def expand_glob(pattern: str, what: str = "images") -> list[Path]:
    """Sorted files matching ``pattern``; an empty match is an error naming the pattern."""
    files = sorted(Path(p) for p in _glob.glob(pattern) if Path(p).is_file())
    if not files:
        raise InputError(f"{pattern}: no {what} match this pattern")
    return files
