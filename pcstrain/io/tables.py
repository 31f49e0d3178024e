"""Two numeric columns of a CSV (a key such as frame or sample, and a value), checked."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.errors import InputError


def read_columns(path: str | os.PathLike, key: str, value: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``key`` and ``value`` columns (the first column other than ``key`` by default) as floats."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.EmptyDataError, pd.errors.ParserError):
        raise InputError(f"{path}: not a CSV file") from None
    if key not in df.columns:
        raise InputError(f"{path}: missing column {key}")
    value = value or next((c for c in df.columns if c != key), None)
    if value is None or value not in df.columns:
        raise InputError(f"{path}: missing column {value or '(a value column)'}")
    k = pd.to_numeric(df[key], errors="coerce").to_numpy(float)
    v = pd.to_numeric(df[value], errors="coerce").to_numpy(float)
    bad = ~np.isfinite(k) | ~np.isfinite(v)
    if bad.any():
        raise InputError(f"{path}: line {int(np.flatnonzero(bad)[0]) + 2}: {key} and {value} must be numbers")
    return k, v
