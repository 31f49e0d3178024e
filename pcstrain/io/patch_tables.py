"""contact-patch's tables out: sections.csv (strain along each section) and peaks.csv."""
from __future__ import annotations

import os

import numpy as np

from pcstrain._atomic import atomic_open


def write_sections_csv(path: str | os.PathLike, results: dict, ids: np.ndarray) -> None:
    """``frame,component,s_mm,raw,smooth,id`` per point of every section, atomically (no value: empty).

    Parameters
    ----------
    path : path-like
    results : dict
        Component name -> its :func:`pcstrain.analysis.contact_patch.analyse_sections` result.
    ids : (N,) int ndarray
        The point ids the sections' indices refer to.
    """
    with atomic_open(path, "w") as fh:
        fh.write("frame,component,s_mm,raw,smooth,id\n")
        for c, res in results.items():
            for k, sec in enumerate(res.sections):
                for s_, r_, m_, i_ in zip(sec.s, sec.raw, sec.smooth, ids[sec.index]):
                    fh.write(f"{k},{c},{s_:.6g},{r_:.9g},{m_:.9g},{i_}\n".replace("nan", ""))


def write_peaks_csv(path: str | os.PathLike, results: dict) -> None:
    """``frame,component,kind,s_mm,value,prominence`` per peak of every section, atomically.

    Parameters
    ----------
    path : path-like
    results : dict
        Component name -> its :func:`pcstrain.analysis.contact_patch.analyse_sections` result.
    """
    with atomic_open(path, "w") as fh:
        fh.write("frame,component,kind,s_mm,value,prominence\n")
        for c, res in results.items():
            for k, found in enumerate(res.peaks):
                for p in found:
                    fh.write(f"{k},{c},{p.kind},{p.s:.6g},{p.value:.9g},{p.prominence:.9g}\n")
