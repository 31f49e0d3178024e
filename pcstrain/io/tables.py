"""CSV tables in: one reader that opens and checks a file, numeric columns, and the long form
(one row per ``frame,id``) that points.csv and strain.csv share."""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pcstrain.errors import InputError

if TYPE_CHECKING:
    import pandas as pd


def read_table(path: str | os.PathLike, kind: str = "", need: tuple[str, ...] = (), hint: str = "") -> "pd.DataFrame":
    """A CSV as a DataFrame, refused with a one-line message when it cannot be one.

    Parameters
    ----------
    path : path-like
    kind : str
        What the file is, for the message on a missing file (``"points"`` gives
        "no such points file").
    need : tuple of str
        Columns that must be present.
    hint : str
        Appended to the missing-column message in brackets (e.g. the columns the format has).

    Returns
    -------
    pandas.DataFrame
        The rows as read (leading blanks in fields skipped); values are not yet checked.

    Raises
    ------
    InputError
        On a missing file, a file that is empty or not CSV, or a missing column.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such {kind + ' ' if kind else ''}file")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: not a CSV file (empty file)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a CSV file ({str(exc).splitlines()[0]})") from None
    require(df, need, path, hint)
    return df


def require(df: "pd.DataFrame", need: tuple[str, ...], path: str | os.PathLike, hint: str = "") -> None:
    """Refuse a table that lacks one of the columns ``need``.

    Parameters
    ----------
    df : pandas.DataFrame
    need : tuple of str
    path : path-like
        The file, for the message.
    hint : str
        Appended to the message in brackets.

    Raises
    ------
    InputError
        ``path: missing column NAME (hint)``.
    """
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]}" + (f" ({hint})" if hint else ""))


def numeric(df: "pd.DataFrame", name: str, path: str | os.PathLike, integer: bool = False,
            blank: bool = False, finite: bool = True) -> np.ndarray:
    """Column ``name`` as numbers, refusing the first value that is not one (naming its line).

    Parameters
    ----------
    df : pandas.DataFrame
        From :func:`read_table`.
    name : str
        The column.
    path : path-like
        The file, for the message.
    integer : bool
        Whole numbers only (returned as int64, exact); blanks are refused.
    blank : bool
        Empty cells are allowed (NaN).
    finite : bool
        Infinities are refused.

    Returns
    -------
    (rows,) float64 or int64 ndarray

    Raises
    ------
    InputError
        ``path: line L: NAME is not a number ('value')``.
    """
    import pandas as pd

    col = pd.to_numeric(df[name], errors="coerce")
    bad = (col.isna() & df[name].notna()).to_numpy(copy=True)  # text that is not a number
    if not blank or integer:
        bad |= col.isna().to_numpy()
    if finite:
        bad |= np.isinf(col.to_numpy(float))
    if integer:
        bad |= (col != np.round(col)).to_numpy() & col.notna().to_numpy()
    if bad.any():
        line = int(np.flatnonzero(bad)[0]) + 2
        what = "an integer" if integer else "a number"
        raise InputError(f"{path}: line {line}: {name} is not {what} ({df[name].iloc[line - 2]!r})")
    return col.to_numpy(np.int64) if integer else col.to_numpy(float)


def long_form(frames: np.ndarray, ids: np.ndarray, path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, int]:
    """Where each row of a long-form table (one row per frame and id) goes in (frame, point) arrays.

    Parameters
    ----------
    frames, ids : (rows,) int64 ndarray
    path : path-like
        The file, for the message.

    Returns
    -------
    ref_ids : (N,) int64 ndarray
        The ids of frame 0, sorted: the points.
    index : (rows,) int ndarray
        Each row's point index into ``ref_ids``.
    n_frames : int

    Raises
    ------
    InputError
        When frame 0 (the reference) or a frame between is missing, an id is not in frame 0,
        or a frame lists an id twice.
    """
    if not len(frames) or frames.min() != 0:
        raise InputError(f"{path}: no frame 0 (the reference)")
    ref_ids = np.unique(ids[frames == 0])
    unknown = ~np.isin(ids, ref_ids)
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise InputError(f"{path}: line {k + 2}: frame {frames[k]}: id {ids[k]} is not in frame 0")
    n_frames = int(frames.max()) + 1
    gap = np.setdiff1d(np.arange(n_frames), frames)
    if gap.size:
        raise InputError(f"{path}: frame {int(gap[0])} is missing")
    index = np.searchsorted(ref_ids, ids)
    key = frames * len(ref_ids) + index
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if dup.size:
        k = order[dup[0] + 1]
        raise InputError(f"{path}: frame {frames[k]}: id {ids[k]} appears twice")
    return ref_ids, index, n_frames


def read_columns(path: str | os.PathLike, key: str, value: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Two numeric columns of a CSV: a key (such as frame or sample) and a value.

    Parameters
    ----------
    path : path-like
    key : str
        The key column.
    value : str, optional
        The value column; by default the first column other than ``key``.

    Returns
    -------
    key, value : (rows,) float64 ndarray

    Raises
    ------
    InputError
        On a missing file or column, or a value that is not a finite number.
    """
    import pandas as pd

    df = read_table(path, need=(key,))
    value = value or next((c for c in df.columns if c != key), None)
    if value is None or value not in df.columns:
        raise InputError(f"{path}: missing column {value or '(a value column)'}")
    k, v = (pd.to_numeric(df[c], errors="coerce").to_numpy(float) for c in (key, value))
    bad = ~np.isfinite(k) | ~np.isfinite(v)
    if bad.any():
        raise InputError(f"{path}: line {int(np.flatnonzero(bad)[0]) + 2}: {key} and {value} must be numbers")
    return k, v


def per_frame(path: str | os.PathLike, frames: np.ndarray, values: np.ndarray, n_frames: int, name: str) -> np.ndarray:
    """Values keyed by frame laid out as one per frame ``0 .. n_frames-1``; frames beyond are ignored.

    Parameters
    ----------
    path : path-like
        The file, for the message.
    frames, values : (rows,) ndarray
    n_frames : int
        Frames of the series the values belong to: each needs one.
    name : str
        What the values are, for the message.

    Returns
    -------
    (n_frames,) float64 ndarray

    Raises
    ------
    InputError
        When a frame of the series has no value.
    """
    out = np.full(n_frames, np.nan)
    f = np.asarray(frames).astype(int)
    ok = (f >= 0) & (f < n_frames)
    out[f[ok]] = values[ok]
    if np.isnan(out).any():
        raise InputError(f"{path}: no {name} for frame {int(np.flatnonzero(np.isnan(out))[0])}")
    return out
