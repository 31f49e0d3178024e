"""The gauge command's outputs: filtered strain.csv, extensometer and inspector tables and plots, gauges.json."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pcstrain.analysis.gauges import FilteredStrain
from pcstrain._atomic import atomic_open, make_folder
from pcstrain.io.jsonio import write_json


def _csv(df, path: Path) -> None:
    with atomic_open(path, "w", newline="") as fh:
        df.to_csv(fh, index=False, float_format="%.9g", na_rep="")


def write_gauges(outdir: str | os.PathLike, ids: np.ndarray, positions: np.ndarray, names: list[str],
                 filtered: FilteredStrain | None, lengths: dict[str, tuple[np.ndarray, np.ndarray]],
                 points: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
    """Write what was asked for into ``outdir`` (see ``pcstrain gauge --help``); gauges.json states the window.

    Parameters
    ----------
    outdir : output folder (made if missing)
    ids, positions : (N,), (F, N, 3) the strain.csv's points
    names : the strain columns, in the order of the values' last axis
    filtered : the strain-window result, or None
    lengths : gauge name "A:B" -> (length (F,) mm, strain (F,))
    points : point id -> (displacement (F, 3) mm, strains (F, K))
    """
    import pandas as pd

    from pcstrain.render.plots import series_plot

    out = make_folder(outdir)
    F, N = positions.shape[:2]
    frames = np.arange(F)
    info: dict = {"window": None, "extensometers": sorted(lengths), "inspected": sorted(points)}
    if filtered is not None:
        pos = positions.reshape(-1, 3)
        data = {"frame": np.repeat(frames, N), "id": np.tile(ids, F), "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}
        data.update({n: filtered.values[..., k].ravel() for k, n in enumerate(names)})
        _csv(pd.DataFrame(data), out / "strain_window.csv")
        info["window"] = {"kind": filtered.kind, "size": filtered.window,
                          "unit": "mm (Gaussian sigma)" if filtered.kind == "gaussian" else "points",
                          "description": filtered.description}
    if lengths:
        rows = [pd.DataFrame({"frame": frames, "gauge": name, "length_mm": L, "strain": e})
                for name, (L, e) in lengths.items()]
        _csv(pd.concat(rows, ignore_index=True), out / "extensometers.csv")
        series_plot(frames, {name: e for name, (_, e) in lengths.items()}, out / "extensometers.png",
                    "extensometer strain (L - L0) / L0", "virtual extensometers")
    if points:
        rows = []
        for k, (disp, strain) in points.items():
            d = {"frame": frames, "id": k, "dX": disp[:, 0], "dY": disp[:, 1], "dZ": disp[:, 2]}
            d.update({n: strain[:, j] for j, n in enumerate(names)})
            rows.append(pd.DataFrame(d))
        _csv(pd.concat(rows, ignore_index=True), out / "inspect.csv")
        series_plot(frames, {f"{k} {n}": s[:, j] for k, (_, s) in points.items() for j, n in enumerate(names)},
                    out / "inspect.png", "strain", "inspected points")
    write_json(info, out / "gauges.json")
