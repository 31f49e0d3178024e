"""Dask clusters for independent tasks: local worker processes or a running scheduler.

Every stage that fans work out (frames of ``reconstruct``, chunks of frames of
``strain``) opens its client here, so the address is checked once, the same way, and
each task gets its share of the cores for numba (a worker's tasks run side by side,
so numba's own threads would otherwise oversubscribe the machine).
"""
from __future__ import annotations

import logging
import socket
from contextlib import contextmanager
from typing import Iterator

from pcstrain._cores import usable_cores
from pcstrain.errors import InputError

#: Seconds to wait for a scheduler to answer before saying it does not.
CONNECT_TIMEOUT_S = 5.0


def check_address(address: str) -> None:
    """Refuse a scheduler address that is malformed or where nothing listens.

    Raises
    ------
    InputError
        Naming ``scheduler`` and the address, within :data:`CONNECT_TIMEOUT_S`.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address, strict=True)
        host, port = parse_host_port(location)
    except (ValueError, TypeError):
        raise InputError(f"`scheduler` {address!r}: not a scheduler address (expected tcp://HOST:PORT)") from None
    if scheme not in ("tcp", "tls"):
        return  # other transports (inproc, ucx) are left to dask
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__.replace("Error", " error").lower()
        raise InputError(f"`scheduler` {address}: no dask scheduler answers there ({reason}); start one with "
                         f"`dask scheduler` or check the address") from None


@contextmanager
def cluster(workers: int = 1, scheduler: str | None = None) -> Iterator[object | None]:
    """A dask client: on ``scheduler`` when given, else on ``workers`` local processes; None for one.

    Local workers run one task at a time each (one thread per process), so results do
    not depend on how many there are.

    Raises
    ------
    InputError
        When ``scheduler`` is malformed or does not answer.
    """
    if not scheduler and workers <= 1:
        yield None
        return
    # dask's own notices (workers joining, leaving, closing) are not the user's business; its errors are.
    # Its modules' loggers have levels of their own (dask's logging config), so each is quietened.
    import distributed  # noqa: F401 -- its loggers exist from here on

    chatter = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
               if name.split(".")[0] == "distributed"]
    levels = [logger.level for logger in chatter]
    for logger in chatter:
        logger.setLevel(logging.ERROR)
    try:
        with _client(workers, scheduler) as client:
            yield client
    finally:
        for logger, level in zip(chatter, levels):
            logger.setLevel(level)


#: dask settings of our own local workers. No statistical profiler: its stack sampling (every 10 ms) costs a
#: share of every task's CPU. Dask's housekeeping beat, which an idle 2-worker cluster spent 67 ms CPU per
#: second on over its processes (13 ms with these): the event loop's health check every 1 s (was 20 ms), the
#: system monitor's statistics for dashboards every 5 s without disk counters (was 500 ms), memory checked
#: every 500 ms (was 100 ms; still often enough for the nanny to stop a runaway task).
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "5s", "distributed.admin.system-monitor.disk": False,
                 "distributed.worker.memory.monitor-interval": "500ms"}


@contextmanager
def _client(workers: int, scheduler: str | None) -> Iterator[object]:
    from distributed import Client, LocalCluster

    if scheduler:
        check_address(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise InputError(f"`scheduler` {scheduler}: {exc}") from None
        with client:
            yield client
        return
    import dask

    with dask.config.set(QUIET_WORKERS), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.ERROR) as local, Client(local) as client:
        yield client


def host_threads(client) -> dict[str, int]:
    """Task slots per host over the cluster's workers (the cores those tasks share)."""
    totals: dict[str, int] = {}
    for info in client.scheduler_info(n_workers=-1)["workers"].values():
        totals[info["host"]] = totals.get(info["host"], 0) + info["nthreads"]
    return totals


def use_core_share(totals: dict[str, int]) -> None:
    """On a worker: give numba and OpenCV this task's share of the host's cores (at least one thread).

    OpenCV's filters (the current images' prefilter) would otherwise run on every core in every worker.
    """
    import cv2
    import numba
    from distributed import get_worker

    worker = get_worker()
    host = worker.address.rpartition("://")[2].rpartition(":")[0]
    slots = totals.get(host, worker.state.nthreads)
    share = max(1, usable_cores() // max(slots, 1))
    numba.set_num_threads(min(numba.config.NUMBA_NUM_THREADS, share))
    cv2.setNumThreads(share)
