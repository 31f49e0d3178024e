"""Animations of a series: the per-frame PNGs (drawn with the same colour limits) as one GIF."""
from __future__ import annotations

import os
from pathlib import Path

from PIL import Image

from pcstrain.errors import InputError
from pcstrain._atomic import atomic_path


def animate(frames: list[str | os.PathLike], path: str | os.PathLike, seconds_per_frame: float = 0.5) -> Path:
    """Write PNG frames as a looping GIF, atomically.

    Parameters
    ----------
    frames : list of path-like
        The PNGs, in order.
    path : path-like
    seconds_per_frame : float

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        When there are no frames.
    """
    if not frames:
        raise InputError(f"{path}: no frames to animate")
    images = [Image.open(f).convert("RGB") for f in frames]
    size = images[0].size
    images = [im if im.size == size else im.resize(size) for im in images]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 * seconds_per_frame), loop=0)
    return Path(path)
