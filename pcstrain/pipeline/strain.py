"""The strain stage of a series, in chunks of frames on a dask cluster or in this process.

Every frame's strain depends only on frame 0's plan (:class:`~pcstrain.analysis.strain.StrainPlan`)
and its own positions, so chunks of frames run anywhere in any order; joined in order they
are the same numbers as one pass here.
"""
from __future__ import annotations

import numpy as np

from pcstrain.analysis.strain import StrainField, StrainPlan
from pcstrain.pipeline.cluster import check_address, cluster, host_threads
from pcstrain.points import PointSeries

#: Positions (frames x points) per task: ~50 MB of float64 shipped to a worker at a time.
VALUES_PER_TASK = 2_000_000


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
