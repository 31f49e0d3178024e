"""The 2-D DIC table: x,y,u,v,exx,eyy,exy,zncc,valid (lost points: empty values, valid 0), and with
adaptive subsets a ``subset`` column (the size each point was matched with, px)."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.dic.engine import DICResult
from pcstrain._atomic import atomic_open


def write_dic_csv(result: DICResult, path: str | os.PathLike) -> None:
    valid = result.valid
    cols = {"x": result.centres[:, 0], "y": result.centres[:, 1], "u": result.u, "v": result.v,
            "exx": result.exx, "eyy": result.eyy, "exy": result.exy,
            "zncc": np.where(valid, result.zncc, np.nan), "valid": valid.astype(int)}
    if result.subset is not None:
        cols["subset"] = result.subset
    # One C-level format of the whole table (a DataFrame's to_csv, and importing pandas for it,
    # took longer than the correlation of a 1024 x 1024 pair); NaN (lost) values become empty.
    row = ",".join("%.7g" if np.asarray(a).dtype.kind == "f" else "%d" for a in cols.values()) + "\n"
    values = np.column_stack([np.asarray(a, float) for a in cols.values()]).ravel().tolist()
    with atomic_open(path, "w", newline="") as fh:
        fh.write(",".join(cols) + "\n")
        fh.write(((row * len(valid)) % tuple(values)).replace("nan", ""))
