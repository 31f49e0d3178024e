"""The strain stage as a run: a point series file in, strain.csv, its ParaView series and strain maps out.

Every frame's strain depends only on frame 0's plan (:class:`~pcstrain.analysis.strain.StrainPlan`)
and its own positions, so chunks of frames run anywhere in any order on a dask cluster; joined
in order they are the same numbers as one pass here.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcstrain.analysis.strain import StrainField, StrainPlan, column_sigmas
from pcstrain.errors import InputError
from pcstrain.io.points_files import read_displacement_covariance, read_series
from pcstrain.io.strain_table import write_strain_csv
from pcstrain.io.vtk import write_strain_vtk
from pcstrain.pipeline.cluster import check_address, cluster, host_threads
from pcstrain.points import PointSeries

log = logging.getLogger(__name__)

#: Positions (frames x points) per task: ~50 MB of float64 shipped to a worker at a time.
VALUES_PER_TASK = 2_000_000


@dataclass
class StrainRun:
    """What a strain run wrote: the field, the ParaView index, the map folder and whether sigmas were written."""

    field: StrainField
    pvd: Path
    maps: Path | None
    sigmas: bool


def _chunk_task(plan: StrainPlan, positions: np.ndarray, valid: np.ndarray, first: int, totals: dict[str, int]):
    from pcstrain.pipeline.cluster import use_core_share

    use_core_share(totals)
    return plan.frames(positions, valid, first)


def strain_series(series: PointSeries, workers: int = 1, scheduler: str | None = None,
                  frames_per_task: int | None = None, **options) -> StrainField:
    """:func:`~pcstrain.analysis.strain.surface_strain` of a series, its frames in chunks on a cluster.

    Parameters
    ----------
    series : PointSeries
    workers : int
        Local dask worker processes; 1 (and no ``scheduler``) computes here.
    scheduler : str or None
        Address of a running dask scheduler.
    frames_per_task : int, optional
        Frames per chunk (default: about :data:`VALUES_PER_TASK` point positions).
    **options
        The options of :func:`~pcstrain.analysis.strain.surface_strain`.

    Returns
    -------
    StrainField
        The same numbers however the frames are split.

    Raises
    ------
    InputError
        On bad options, a frame with too few valid points, or a ``scheduler`` that is malformed or
        does not answer.
    """
    if scheduler:
        check_address(scheduler)  # before frame 0's work, not after it
    plan = StrainPlan.prepare(series, **options)
    F, N = series.valid.shape
    if workers <= 1 and not scheduler:
        return plan.field(series, *plan.frames(series.positions, series.valid))
    step = frames_per_task or max(1, VALUES_PER_TASK // max(N, 1))
    with cluster(workers, scheduler) as client:
        totals = host_threads(client)
        [shared] = client.scatter([plan], broadcast=True)
        tasks = [client.submit(_chunk_task, shared, series.positions[a:a + step], series.valid[a:a + step], a, totals,
                               pure=False) for a in range(0, F, step)]
        parts = client.gather(tasks)
    return plan.field(series, np.concatenate([p[0] for p in parts]), [m for p in parts for m in p[1]],
                      [c for p in parts for c in p[2]])


def maps_folder(output: Path) -> Path:
    """The folder of a strain.csv's maps: ``STEM_maps`` beside it."""
    return output.parent / f"{output.stem}_maps"


def run_strain(points: Path, surface: str, output: Path, *, measure: str = "stretch", spacing: int | None = None,
               normal: np.ndarray | None = None, axis: str | None = None, weighting: str = "plain",
               radial: str | None = None, smooth: int = 1, maps: bool = False, workers: int = 1,
               scheduler: str | None = None) -> StrainRun:
    """Strain of a point series written as strain.csv, ``STEM.pvd`` and, with ``maps``, PNG maps.

    A series.h5 with displacement covariances (subset-DIC reconstructions) also gets
    ``sigma_<column>`` columns in strain.csv and the VTK, propagated through the CST;
    a points.csv has none. With ``smooth`` > 1 they are not written: the averaged
    frames' covariances are not those stored.

    Parameters
    ----------
    points : Path
        points.csv or series.h5.
    surface, measure, spacing, normal, axis, weighting, radial
        As :func:`pcstrain.analysis.strain.surface_strain`; ``radial`` defaults to
        ``axis`` when ``axis`` is given, else ``hoop``.
    output : Path
        The strain.csv.
    smooth : int
        Average every point's position over this many frames first (odd).
    workers, scheduler
        Chunks of frames on local dask processes or a running scheduler (:func:`strain_series`).
    maps : bool
        Write every strain column of every frame after the first as a PNG on one colour
        scale per column into :func:`maps_folder`: the unrolled surface (arc length,
        height; the whole circumference for a 360-degree cloud, cut where the points
        leave the widest gap) for a cylinder, plane coordinates for a plane.

    Returns
    -------
    StrainRun

    Raises
    ------
    InputError
        On an unreadable series or an option that does not apply to ``surface``.
    """
    if surface != "cylinder" and (radial is not None or axis is not None):
        raise InputError("`radial` and `axis` apply to `surface` cylinder")
    if workers < 1:
        raise InputError(f"`workers` {workers}: must be at least 1")
    series = read_series(points)
    covariance = read_displacement_covariance(points)
    if smooth != 1:
        from pcstrain.analysis.smoothing import smooth_series

        series = smooth_series(series, smooth)
        if covariance is not None:
            log.warning("%s: strain sigmas are not written with `smooth` %d (the averaged positions' covariances "
                        "are not those stored)", points, smooth)
            covariance = None
    if surface == "cylinder":
        radial = radial or ("axis" if axis is not None else "hoop")
    field = strain_series(series, workers, scheduler, surface=surface, measure=measure, spacing=spacing,
                          normal=normal, axis=axis or "frame", weighting=weighting, radial=radial or "hoop")
    sigmas = column_sigmas(field, covariance) if covariance is not None else None
    write_strain_csv(field, output, sigmas)
    fields = {n: field[n] for n in field.names} | {f"sigma_{n}": v for n, v in (sigmas or {}).items()}
    pvd = write_strain_vtk(field.positions, field.mesh.triangles, fields, output.parent, output.stem, ids=field.ids)
    folder = None
    if maps:
        folder = maps_folder(output)
        write_maps(field, folder)
    return StrainRun(field, pvd, folder, sigmas is not None)


def write_maps(field: StrainField, folder: Path) -> None:
    """Every strain column of frames 1.. as ``COLUMN_FRAME.png``, one colour scale (p1..p99) per column.

    Parameters
    ----------
    field : StrainField
    folder : Path
        Created if missing.
    """
    from pcstrain._atomic import make_folder
    from pcstrain.render.plots import field_map, unrolled_map

    make_folder(folder)
    F = field.values.shape[0]
    width = max(2, len(str(F - 1)))
    a, b = field.domain[:, 0], field.domain[:, 1]
    for name in field.columns:
        later = field[name][1:]
        limits = tuple(np.nanpercentile(later, [1, 99])) if np.isfinite(later).any() else None
        for k in range(1, F):
            path = folder / f"{name}_{k:0{width}d}.png"
            if not np.isfinite(field[name][k]).any():
                log.warning("%s: frame %d has no %s to draw", path, k, name)
                continue
            if field.surface == "cylinder":
                unrolled_map(a, b, field[name][k], path, name, limits, f"frame {k}")
            else:
                field_map(a, b, field[name][k], path, name, limits, f"frame {k}")
