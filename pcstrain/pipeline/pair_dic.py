"""2-D DIC of one image pair read from files, in memory bounded by the region of interest.

Both images are decoded before numba starts (its ~150 MB would otherwise sit beside a full
decoded image), and an image far larger than the region's box is handed to the engine as a
read-only map of a nameless temporary file, of which the engine reads the region's part alone.
Bad values and unreadable images are refused before numba's start-up, too.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pcstrain.errors import InputError

if TYPE_CHECKING:
    from pcstrain.dic.engine import DICResult

#: An image over MAP_BYTES and MAP_RATIO times the region's box is handed to the engine as a
#: file-backed map (a 10240² 8-bit image is 100 MB).
MAP_BYTES, MAP_RATIO = 16 * 2**20, 4


def correlate_files(ref: Path, cur: Path, output: Path, rect: tuple[int, int, int, int] | None = None,
                    mask: Path | None = None, **settings) -> "DICResult":
    """Match ``cur`` against ``ref`` on a grid over the region and write the DIC table to ``output``.

    Parameters
    ----------
    ref, cur : Path
        Greyscale images of one size.
    output : Path
        The CSV to write (:func:`pcstrain.io.dic_table.write_dic_csv`), atomically.
    rect : (x0, y0, x1, y1), optional
        Inclusive rectangle of the region of interest.
    mask : Path, optional
        Mask image: its non-zero pixels are in the region.
    **settings
        The fields of :class:`pcstrain.dic.engine.DICSettings`.

    Returns
    -------
    DICResult

    Raises
    ------
    InputError
        On unreadable or mismatched images and bad settings.
    """
    from pcstrain.dic.roi import roi_mask
    from pcstrain.io import images

    a = images.read_grey(ref, native=True)
    m = images.read_grey(mask, native=True) if mask is not None else None  # a float copy: 8x an 8-bit mask
    region = roi_mask(a.shape, rect=rect, mask=m)
    del m
    box = _roi_box(region, max(settings.get("subset", 31), settings.get("subset_max") or 0))
    a = _mapped_if_large(a, ref, box)
    # Mapped, the reference is out of memory: the current image (as large) is decoded before numba too.
    # Otherwise it is read once the reference is prepared and freed: one full image at a time.
    b = _current_image(cur, ref, a.shape, box) if isinstance(a, np.memmap) else None

    from pcstrain.dic.engine import DICSettings, Reference
    from pcstrain.io.dic_table import write_dic_csv

    reference = Reference.prepare(a, DICSettings(**settings), roi=region)
    shape = a.shape
    del a, region
    result = reference.match(b if b is not None else _current_image(cur, ref, shape, box))
    write_dic_csv(result, output)
    return result


def _roi_box(region: np.ndarray, reach: int) -> tuple[int, int]:
    """(H, W) of the box around the region of interest grown by ``reach`` px on each side, within the image."""
    rows, cols = np.flatnonzero(region.any(axis=1)), np.flatnonzero(region.any(axis=0))
    if not len(rows):
        return 0, 0
    h, w = region.shape
    return (min(rows[-1] + reach, h - 1) - max(rows[0] - reach, 0) + 1,
            min(cols[-1] + reach, w - 1) - max(cols[0] - reach, 0) + 1)


def _mapped_if_large(img: np.ndarray, path: Path, box: tuple[int, int]) -> np.ndarray:
    """``img``, or a read-only map of a temporary file holding it when it is large against ``box``."""
    if img.nbytes <= MAP_BYTES or img.shape[0] * img.shape[1] <= MAP_RATIO * box[0] * box[1]:
        return img
    from pcstrain.io.images import mapped_copy

    return mapped_copy(img, path)


def _current_image(cur: Path, ref: Path, shape: tuple[int, int], box: tuple[int, int]) -> np.ndarray:
    """The current image, checked to be the reference's size, mapped when large against ``box``."""
    from pcstrain.io import images

    b = images.read_grey(cur, native=True)
    if b.shape != shape:
        raise InputError(f"{cur}: image is {b.shape[1]}x{b.shape[0]}, the reference {ref} is {shape[1]}x{shape[0]}")
    return _mapped_if_large(b, cur, box)
