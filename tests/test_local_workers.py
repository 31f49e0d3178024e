"""Local dask workers: each task runs numba and OpenCV on its share of the cores, so that workers side by
side do not oversubscribe the machine, and dask's housekeeping is kept from the frames' CPU."""
import pytest

from pcstrain._cores import usable_cores
from pcstrain.pipeline.cluster import QUIET_WORKERS, cluster, host_threads


@pytest.fixture(scope="module")
def client():
    with cluster(2) as client:
        yield client


def test_local_workers_run_numba_and_opencv_on_their_share_of_the_cores(client):
    def threads(totals):
        import cv2
        import numba

        from pcstrain.pipeline.cluster import use_core_share

        use_core_share(totals)
        return numba.get_num_threads(), cv2.getNumThreads()

    got = client.gather([client.submit(threads, host_threads(client), pure=False) for _ in range(2)])
    share = max(1, usable_cores() // 2)
    assert got == [(share, share)] * 2


def test_local_workers_keep_housekeeping_down(client):
    def settings():
        import dask

        return {name: dask.config.get(name) for name in QUIET_WORKERS}

    assert "distributed.admin.tick.interval" in QUIET_WORKERS
    for got in client.run(settings).values():
        assert got == QUIET_WORKERS
