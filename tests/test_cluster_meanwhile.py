"""The local cluster boots while frame 0 is prepared, and is closed whatever happens meanwhile."""
import threading
import time
from contextlib import contextmanager

import pytest

import pcstrain.pipeline.cluster as cl
from pcstrain.errors import InputError


@pytest.fixture
def slow_cluster(monkeypatch):
    """A stand-in for :func:`cluster` that takes 0.3 s to come up and records what happens to it."""
    log = []

    @contextmanager
    def fake(workers, scheduler):
        log.append(("enter", threading.get_ident()))
        time.sleep(0.3)
        if scheduler == "refused":
            raise InputError("`scheduler` refused: no dask scheduler answers there")
        log.append(("up", time.monotonic()))
        try:
            yield "client"
        except BaseException as exc:
            log.append(("closed with", type(exc).__name__, threading.get_ident()))
            raise
        log.append(("closed", None, threading.get_ident()))

    monkeypatch.setattr(cl, "cluster", fake)
    return log


def test_the_caller_works_while_the_cluster_boots_and_it_closes_in_its_own_thread(slow_cluster):
    with cl.cluster_meanwhile(2) as client:
        started = time.monotonic()  # before the cluster is up: the caller's frame 0 runs now
        assert client() == "client"
    up = dict((e[0], e[1]) for e in slow_cluster if e[0] == "up")["up"]
    assert started < up
    assert slow_cluster[-1][:2] == ("closed", None) and slow_cluster[-1][2] == slow_cluster[0][1]


def test_an_error_meanwhile_closes_the_cluster_and_is_raised(slow_cluster):
    with pytest.raises(InputError, match="frame 0"):
        with cl.cluster_meanwhile(2):
            raise InputError("frame 0 matches nothing")
    assert slow_cluster[-1][:2] == ("closed with", "InputError")


def test_the_clusters_own_error_is_raised_when_asked_for_or_on_leaving(slow_cluster):
    with pytest.raises(InputError, match="refused"):
        with cl.cluster_meanwhile(2, "refused") as client:
            client()
    with pytest.raises(InputError, match="refused"):
        with cl.cluster_meanwhile(2, "refused"):
            pass
