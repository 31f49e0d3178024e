"""More than two cameras: every listed camera's ray enters the intersection."""
import numpy as np
import pytest

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import look_at
from pcstrain.synth.speckle import Speckle


def _rig(names):
    cams = {}
    for name, x in zip(("a", "b", "c"), (-90.0, 0.0, 90.0)):
        R, t = look_at([x, -20.0, -400.0], [0.0, 0.0, 0.0], up=(0.0, -1.0, 0.0))
        cams[name] = Camera(K=[[2000, 0, 399.5], [0, 2000, 299.5], [0, 0, 1]], R=R, t=t, image_size=(800, 600))
    return Rig({n: cams[n] for n in names})


def _displacement_error(names):
    rig = _rig(names)
    speckle = Speckle.random(140, 110, radius=0.25, density=0.5, seed=8)
    plane = Plane(np.eye(3), np.array([-70.0, -55.0, 0.0]))
    shift = np.array([0.15, -0.1, 0.2])
    rng = np.random.default_rng(2)

    def images(d):
        moved = Plane(np.eye(3), plane.t + d)
        return [render(c, moved, speckle.evaluate, rng=rng, supersample=2).astype(float) for c in rig.cameras.values()]

    recon = StereoReconstructor(rig, images(np.zeros(3)), DICSettings(step=20))
    frame, _ = recon.frame(images(shift))
    ok = recon.frame0.valid & frame.valid
    err = frame.points[ok] - recon.frame0.points[ok] - shift
    return ok.sum(), np.sqrt(np.mean(np.sum(err ** 2, axis=1))), frame


@pytest.mark.slow  # 46 s of rendering; the 4-camera ring and 360-degree pair tests keep N-camera rays in CI
def test_three_cameras_intersect_all_rays():
    n3, rms3, frame = _displacement_error(("a", "b", "c"))
    n2, rms2, _ = _displacement_error(("a", "c"))
    assert frame.pixels.shape[0] == 3
    assert n3 > 300 and rms3 < 0.002
    # A third view adds information: it must not make the displacement worse.
    assert rms3 < 1.1 * rms2
