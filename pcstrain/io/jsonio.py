"""Strict JSON output: what every other tool's parser accepts (no NaN or Infinity tokens)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pcstrain._atomic import atomic_open


def strict(obj: Any) -> Any:
    """``obj`` with numpy values made plain Python and every NaN or infinity made None (JSON null).

    Parameters
    ----------
    obj : nested dicts, lists, tuples, numpy arrays and scalars, paths, numbers, strings

    Returns
    -------
    The same structure built of dict, list, str, int, float (finite), bool and None.
    """
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        return strict(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write ``obj`` as strict, indented JSON (see :func:`strict`), atomically.

    Parameters
    ----------
    obj : nested dicts, lists, numpy arrays and scalars, paths, numbers, strings
    path : path-like

    Returns
    -------
    Path
        ``path``.
    """
    with atomic_open(path, "w") as fh:
        json.dump(strict(obj), fh, indent=2, allow_nan=False)
        fh.write("\n")
    return Path(path)
