"""A frame's camera matches run side by side on numba's threads, with the results of one thread."""
import threading

import numba
import numpy as np
import pytest

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICSettings, Reference
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import look_at
from pcstrain.synth.speckle import Speckle


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_frame_matches_cameras_side_by_side_as_on_one_thread(monkeypatch):
    cams = {}
    for name, x in (("a", -60.0), ("b", 60.0)):
        R, t = look_at([x, -10.0, -400.0], [0.0, 0.0, 0.0], up=(0.0, -1.0, 0.0))
        cams[name] = Camera(K=[[1500, 0, 199.5], [0, 1500, 149.5], [0, 0, 1]], R=R, t=t, image_size=(400, 300))
    rig = Rig(cams)
    speckle = Speckle.random(100, 80, radius=0.3, density=0.5, seed=3)
    rng = np.random.default_rng(4)

    def images(d):
        plane = Plane(np.eye(3), np.array([-50.0, -40.0, 0.0]) + d)
        return [render(c, plane, speckle.evaluate, rng=rng).astype(float) for c in rig.cameras.values()]

    recon = StereoReconstructor(rig, images(np.zeros(3)), DICSettings(step=12))
    moved = images(np.array([0.1, -0.05, 0.1]))
    threads = set()
    match = Reference.match

    def spy(self, *args, **kwargs):
        threads.add(threading.get_ident())
        return match(self, *args, **kwargs)

    monkeypatch.setattr(Reference, "match", spy)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(2)
        side, _ = recon.frame(moved)
        assert len(threads) == 2  # each camera on its own thread
        threads.clear()
        numba.set_num_threads(1)
        alone, _ = recon.frame(moved)
        assert len(threads) == 1
    finally:
        numba.set_num_threads(before)
    assert side.valid.sum() > 300
    for name in ("points", "valid", "zncc", "pixels", "covariance", "displacement_covariance"):
        np.testing.assert_array_equal(getattr(side, name), getattr(alone, name), err_msg=name)
