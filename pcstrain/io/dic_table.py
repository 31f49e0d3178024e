"""The 2-D DIC table: x,y,u,v,exx,eyy,exy,zncc,valid (lost points: empty values, valid 0), and with
adaptive subsets a ``subset`` column (the size each point was matched with, px)."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.dic.engine import DICResult
from pcstrain._atomic import atomic_open


def write_dic_csv(result: DICResult, path: str | os.PathLike) -> None:
    import pandas as pd

    valid = result.valid
    df = pd.DataFrame({
        "x": result.centres[:, 0], "y": result.centres[:, 1], "u": result.u, "v": result.v,
        "exx": result.exx, "eyy": result.eyy, "exy": result.exy,
        "zncc": np.where(valid, result.zncc, np.nan), "valid": valid.astype(int)})
    if result.subset is not None:
        df["subset"] = result.subset
    with atomic_open(path, "w", newline="") as fh:
        df.to_csv(fh, index=False, float_format="%.7g", na_rep="")
