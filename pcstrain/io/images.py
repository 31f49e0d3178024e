"""Image decoding: anything OpenCV reads, as a float grey image."""
from __future__ import annotations

import glob as _glob
import logging
import os
import re
import struct
import threading
from pathlib import Path

import cv2
import numpy as np

from pcstrain.errors import InputError

log = logging.getLogger(__name__)


def read_grey(path: str | os.PathLike, native: bool = False) -> np.ndarray:
    """Read an image as grey levels in the file's own scale (8- or 16-bit).

    Colour is converted with OpenCV's luminance weights.

    Parameters
    ----------
    path : path-like
    native : bool
        Keep the file's own type (uint8, uint16, float32) instead of float64: an eighth
        of the memory for 8-bit images.

    Returns
    -------
    (H, W) ndarray

    Raises
    ------
    InputError
        Naming the file when it is missing, empty or does not decode.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    flags = cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR
    # Decoded from the file itself: holding the file's bytes as well would add its size to the peak.
    img = _read_into(path, flags)
    if img is None:  # a path OpenCV cannot open itself (e.g. non-ASCII on Windows): decode its bytes
        img = cv2.imdecode(np.fromfile(str(path), dtype=np.uint8), flags)
    if img is None or img.size == 0:
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img if native else img.astype(np.float64)


def _png_grey_header(path: Path) -> tuple[tuple[int, int], type] | None:
    """(H, W) and the array type of a grey 8- or 16-bit PNG from its IHDR chunk, else None."""
    with open(path, "rb") as fh:
        head = fh.read(26)
    if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    width, height = struct.unpack(">II", head[16:24])
    depth, colour = head[24], head[25]
    if colour != 0 or depth not in (8, 16) or width == 0 or height == 0:  # colour type 0: grey, no alpha
        return None
    return (height, width), (np.uint8 if depth == 8 else np.uint16)


_LOG_LEVEL = threading.Lock()


def _opencv_reads_header(path: Path) -> bool:
    """Whether OpenCV's header reader accepts the file, without its log lines on a failure (the
    decoder's refusal is reported once, by the caller)."""
    with _LOG_LEVEL:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        try:
            return cv2.imcount(str(path)) > 0
        finally:
            cv2.utils.logging.setLogLevel(level)


def _read_into(path: Path, flags: int) -> np.ndarray | None:
    """``cv2.imread``, into an array made beforehand for a sound grey PNG: left to allocate its own,
    OpenCV decodes into a buffer and copies it out (twice the image's size at the peak)."""
    header = _png_grey_header(path)
    # OpenCV hands a given array back undecoded when its own header reader fails (a file cut inside
    # its first data chunk, a damaged IHDR); imcount runs that reader alone.
    if header is not None and _opencv_reads_header(path):
        try:
            dst = np.empty(*header)
        except MemoryError:
            raise InputError(f"{path}: a {header[0][1]}x{header[0][0]} image does not fit in memory") from None
        try:
            return cv2.imread(str(path), dst, flags)  # None when the data do not decode
        except cv2.error:  # another shape or type than the header said, or more pixels than OpenCV takes
            del dst
    try:
        return cv2.imread(str(path), flags)
    except cv2.error as err:  # e.g. more pixels than OpenCV decodes
        raise InputError(f"{path}: not a readable image (OpenCV: {err.err})") from None


def mapped_copy(img: np.ndarray, path: str | os.PathLike) -> np.ndarray:
    """``img``'s pixels in a temporary file, as a read-only memory map of it.

    Slicing the map reads only the pages used, and those are the file's, which the system can
    evict: an image far larger than the part of it that is used costs little memory. The file
    (in ``TMPDIR``) has no name, so nothing is left behind when the process ends, however it ends.

    Parameters
    ----------
    img : ndarray
        The decoded image; free it after the call.
    path : path-like
        The image's file, for the message.

    Returns
    -------
    np.memmap
        Of ``img``'s shape, type and values.

    Raises
    ------
    InputError
        Naming the file when the temporary folder has no room for its pixels.
    """
    import tempfile

    img = np.ascontiguousarray(img)
    try:
        with tempfile.TemporaryFile() as fh:  # nameless (O_TMPFILE), or unlinked at once where there is none
            # Written, not mapped for writing: a full disk is an error here, not a signal at a page's first use.
            fh.write(memoryview(img).cast("B"))  # the system's error, where ndarray.tofile gives a count
            fh.flush()
            return np.memmap(fh, dtype=img.dtype, mode="r", shape=img.shape)  # the map outlives the file object
    except OSError as err:
        raise InputError(f"{path}: cannot hold its {img.nbytes / 2**20:.0f} MB of decoded pixels in a temporary "
                         f"file ({err.strerror or err}); free space in {tempfile.gettempdir()} "
                         "or set TMPDIR to another folder") from None


def read_grey_u8(path: str | os.PathLike) -> np.ndarray:
    """Read an image as 8-bit grey (for OpenCV detectors), rescaling 16-bit input.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    (H, W) uint8 ndarray

    Raises
    ------
    InputError
        As :func:`read_grey`.
    """
    img = read_grey(path, native=True)
    if img.dtype == np.uint8:  # already 8-bit: no float copy of a many-megapixel image
        return img
    img = img.astype(np.float64)
    top = 255.0 if img.max(initial=0) <= 255 else 65535.0
    return np.clip(np.round(img * (255.0 / top)), 0, 255).astype(np.uint8)


def read_grey_u8_all(paths: list) -> list[np.ndarray]:
    """:func:`read_grey_u8` of every path, decoded in a thread per core (OpenCV releases the GIL).

    Parameters
    ----------
    paths : list of path-like

    Returns
    -------
    list of (H, W) uint8 ndarray
        In the order of ``paths``.

    Raises
    ------
    InputError
        As :func:`read_grey`, for the first unreadable path.
    """
    from concurrent.futures import ThreadPoolExecutor

    from pcstrain._cores import usable_cores

    with ThreadPoolExecutor(max_workers=max(1, min(len(paths), usable_cores()))) as pool:
        return list(pool.map(read_grey_u8, paths))


def natural_key(path: str | os.PathLike) -> tuple:
    """Sort key that compares the numbers in a path as numbers: ``L_2`` before ``L_10``.

    Text runs compare as text and digit runs by value; equal values (``L_02``, ``L_2``)
    fall back to the text, so the order is total.
    """
    text = str(path)
    return tuple(int(part) if k % 2 else part for k, part in enumerate(re.split(r"(\d+)", text))), text


def expand_glob(pattern: str, what: str = "images") -> list[Path]:
    """Files matching ``pattern`` in natural order (frame_2 before frame_10).

    Parameters
    ----------
    pattern : str
    what : str
        What the files are, for the message.

    Returns
    -------
    list of Path

    Raises
    ------
    InputError
        When nothing matches, naming the pattern.
    """
    files = sorted((Path(p) for p in _glob.glob(pattern) if Path(p).is_file()), key=natural_key)
    if not files:
        raise InputError(f"{pattern}: no {what} match this pattern")
    return files


def _frame_numbers(files: list[Path]) -> list[int] | None:
    """The one number in the file names that changes from file to file, or None when that is unclear."""
    numbers = [[int(v) for v in re.findall(r"\d+", f.name)] for f in files]
    if len(files) < 2 or len({len(n) for n in numbers}) != 1:
        return None
    varying = [k for k in range(len(numbers[0])) if len({n[k] for n in numbers}) > 1]
    return [n[varying[0]] for n in numbers] if len(varying) == 1 else None


def pair_frames(files: dict[str, list[Path]]) -> list[list[Path]]:
    """Pair each camera's files by their order into frames (one path per camera, in ``files``' order).

    Different counts are refused. Where every camera's names carry one frame number,
    a pairing whose numbers disagree (beyond one constant offset, e.g. counting from 0
    against from 1) is warned about, naming the first such frame.

    Parameters
    ----------
    files : dict of camera name to paths in frame order

    Returns
    -------
    list of list of Path
        ``frames[k][c]``: camera ``c``'s image of frame ``k``.

    Raises
    ------
    InputError
        When the cameras have different numbers of files.
    """
    names = list(files)
    counts = {n: len(f) for n, f in files.items()}
    if len(set(counts.values())) != 1:
        raise InputError("the globs have different frame counts: " + ", ".join(f"{n} {c}" for n, c in counts.items()))
    first = _frame_numbers(files[names[0]])
    for name in names[1:]:
        other = _frame_numbers(files[name])
        if first is None or other is None:
            continue
        offset = other[0] - first[0]
        wrong = [k for k, (a, b) in enumerate(zip(first, other)) if b - a != offset]
        if wrong:
            k = wrong[0]
            log.warning("frame %d pairs %s with %s, whose numbers disagree with the other pairs' (%d frames so): "
                        "check that both globs hold the same moments", k, files[names[0]][k], files[name][k],
                        len(wrong))
    return [[files[n][k] for n in names] for k in range(counts[names[0]])]
