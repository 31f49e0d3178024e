"""Each task on local dask workers runs numba and OpenCV on its share of the cores, so that workers side by
side do not oversubscribe the machine."""
from pcstrain._cores import usable_cores
from pcstrain.pipeline.cluster import cluster, host_threads


def test_local_workers_run_numba_and_opencv_on_their_share_of_the_cores():
    def threads(totals):
        import cv2
        import numba

        from pcstrain.pipeline.cluster import use_core_share

        use_core_share(totals)
        return numba.get_num_threads(), cv2.getNumThreads()

    with cluster(2) as client:
        got = client.gather([client.submit(threads, host_threads(client), pure=False) for _ in range(2)])
    share = max(1, usable_cores() // 2)
    assert got == [(share, share)] * 2
