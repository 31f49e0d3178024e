"""A real dask cluster on localhost: `dask scheduler` and `dask worker` processes, `--scheduler` runs."""
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from pcstrain.io.calibration import save_rig
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle

from test_cli_calibrate import _assert_one_line_error, _run

ROOT = Path(__file__).resolve().parents[1]
N_FRAMES = 10


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A small stereo series: a plane stretching by 0.05 % per frame, 320 x 256 px per camera."""
    folder = tmp_path_factory.mktemp("scene")
    rig, R0, t0 = layout_rig(150.0, 300.0, np.radians(14.0), 1300.0, (320, 256))
    speckle = Speckle.random(200, 160, radius=0.4, density=0.5, seed=1)
    plane = Plane(R0, R0 @ np.array([-100.0, -80.0, 0.0]) + t0)
    rng = np.random.default_rng(0)
    for k in range(N_FRAMES):
        pattern = lambda a, b, e=0.0005 * k: speckle.evaluate(a / (1 + e), b)  # noqa: E731
        for name, cam in rig.cameras.items():
            cv2.imwrite(str(folder / f"{name}_{k:02d}.png"), render(cam, plane, pattern, rng=rng, supersample=1))
    save_rig(rig, folder / "calibration.json")
    return folder


def _args(images: str, calibration: Path, out: Path) -> list[str]:
    return ["reconstruct", "--calibration", str(calibration), "--left", f"{images}/left_*.png",
            "--right", f"{images}/right_*.png", "-o", str(out), "--step", "16"]


class _Cluster:
    """`dask scheduler` and `dask worker` processes (no nanny, so a killed worker stays dead)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder  # the workers' working directory: not the scene's
        self.env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
        self.file = folder / "scheduler.json"
        self.scheduler = self._start("scheduler", "--scheduler-file", str(self.file), "--port", "0", "--no-dashboard")
        deadline = time.time() + 60
        while not self.file.exists() and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)  # written, not only created
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [self.start_worker() for _ in range(2)]
        self.wait_for(2)

    def _start(self, *args: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=self.folder, env=self.env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def start_worker(self) -> subprocess.Popen:
        return self._start("worker", "--scheduler-file", str(self.file), "--nthreads", "1", "--no-nanny",
                           "--no-dashboard")

    def wait_for(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(n, timeout=60)

    def close(self) -> None:
        for proc in self.workers + [self.scheduler]:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    c = _Cluster(tmp_path_factory.mktemp("workers"))
    yield c
    c.close()


@pytest.fixture(scope="module")
def serial(scene, tmp_path_factory):
    """points.csv of the same run in this process, one frame after another."""
    from pcstrain.cli import main

    out = tmp_path_factory.mktemp("serial")
    try:
        main(["--quiet"] + _args(str(scene), scene / "calibration.json", out))
    except SystemExit as exc:
        assert not exc.code
    return (out / "points.csv").read_bytes()


def test_scheduler_run_is_identical_to_one_worker(scene, dask_cluster, serial, tmp_path, capsys):
    out = tmp_path / "cluster"
    code, _, err = _run(_args(str(scene), scene / "calibration.json", out) + ["--scheduler", dask_cluster.address],
                        capsys)
    assert code == 0, err
    assert err == ""  # dask's notices stay out of the user's way
    assert (out / "points.csv").read_bytes() == serial


def test_killed_worker_is_replaced_and_the_output_is_identical(scene, dask_cluster, serial, tmp_path, capsys):
    out = tmp_path / "killed"
    at_kill = []

    def kill_then_replace():
        while not list((out / "frames").glob("frame_0000[1-9].npz")):
            time.sleep(0.01)
        at_kill.append(len(list((out / "frames").glob("frame_*.npz"))))
        victim = dask_cluster.workers.pop(0)
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        dask_cluster.workers.append(dask_cluster.start_worker())

    killer = threading.Thread(target=kill_then_replace, daemon=True)
    killer.start()
    code, _, err = _run(_args(str(scene), scene / "calibration.json", out) + ["--scheduler", dask_cluster.address],
                        capsys)
    killer.join(timeout=60)
    assert code == 0, err
    assert at_kill and at_kill[0] < N_FRAMES, "the worker was killed after the run, proving nothing"
    assert (out / "points.csv").read_bytes() == serial
    dask_cluster.wait_for(2)  # the replacement joined


def test_workers_that_cannot_read_the_images_say_so(scene, dask_cluster, tmp_path, capsys, monkeypatch):
    # /proc/self/cwd is each process's own folder: these paths exist for this process only,
    # as on a cluster without a shared filesystem.
    monkeypatch.chdir(scene)
    out = tmp_path / "unshared"
    code, _, err = _run(_args("/proc/self/cwd", scene / "calibration.json", out) + ["--scheduler",
                                                                                     dask_cluster.address], capsys)
    _assert_one_line_error(code, err, "cannot read /proc/self/cwd/", "shared filesystem")
    assert not (out / "points.csv").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address, needle", [(None, "no dask scheduler answers there"),
                                             ("not a url", "not a scheduler address"),
                                             ("tcp://127.0.0.1", "not a scheduler address")])
def test_bad_scheduler_is_one_line_within_seconds(scene, tmp_path, capsys, address, needle):
    address = address or f"tcp://127.0.0.1:{_free_port()}"
    t = time.perf_counter()
    code, _, err = _run(_args(str(scene), scene / "calibration.json", tmp_path / "out") + ["--scheduler", address],
                        capsys)
    assert time.perf_counter() - t < 10
    _assert_one_line_error(code, err, address, needle)


def test_strain_in_chunks_on_the_cluster_is_identical_to_one_pass(dask_cluster, serial, tmp_path, capsys,
                                                                  monkeypatch):
    import pcstrain.pipeline.strain as stage

    points = tmp_path / "points.csv"
    points.write_bytes(serial)
    monkeypatch.setattr(stage, "VALUES_PER_TASK", 1)  # one frame a task: N_FRAMES chunks
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    args = ["strain", "--points", str(points), "--surface", "plane", "-o"]
    code, _, err = _run(args + [str(here / "strain.csv")], capsys)
    assert code == 0, err
    code, _, err = _run(args + [str(there / "strain.csv"), "--scheduler", dask_cluster.address], capsys)
    assert code == 0, err
    assert err == ""
    written = sorted(p.relative_to(here) for p in here.rglob("*") if p.is_file())
    assert len(written) > N_FRAMES  # strain.csv, the PVD and a VTP per frame
    for name in written:
        assert (there / name).read_bytes() == (here / name).read_bytes(), name
