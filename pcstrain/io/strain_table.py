"""strain.csv: per point and frame, the contract's columns; lost points have empty strains."""
from __future__ import annotations

import os

import numpy as np

from pcstrain.analysis.strain import StrainField
from pcstrain.io.atomic import atomic_open

COLUMNS = {"plane": ("e_xx", "e_yy", "e_xy"), "cylinder": ("e_axial", "e_circ", "e_radial")}


def write_strain_csv(field: StrainField, valid: np.ndarray, path: str | os.PathLike) -> None:
    """Write ``frame,id,X,Y,Z,<strains>`` for every point and frame, atomically."""
    import pandas as pd

    F, N = valid.shape
    pos = np.where(valid[..., None], field.positions, np.nan).reshape(-1, 3)
    data = {"frame": np.repeat(np.arange(F), N), "id": np.tile(field.ids, F),
            "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}
    for name in COLUMNS[field.surface]:
        data[name] = field[name].ravel()
    with atomic_open(path, "w", newline="") as fh:
        pd.DataFrame(data).to_csv(fh, index=False, float_format="%.9g", na_rep="")
