"""A frame whose images are frame 0's own (a static start, a duplicated file) keeps every frame-0 point:
its matches correlate perfectly, so the field's median ZNCC deficit is ~0 and cannot scale a misfit limit."""
import numpy as np

from pcstrain.dic.engine import DICSettings
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle


def test_a_frame_identical_to_frame_0_keeps_every_point():
    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 450.0, (256, 192))
    speckle = Speckle.random(120, 100, radius=1.2, density=0.5, seed=5)
    plane = Plane(R0, R0 @ np.array([-60.0, -50.0, 0.0]) + t0)
    rng = np.random.default_rng(0)
    images = [np.round(render(cam, plane, speckle.evaluate, rng=rng, supersample=2)).clip(0, 255).astype(np.uint8)
              for cam in rig.cameras.values()]
    recon = StereoReconstructor(rig, images, DICSettings(subset=21, step=12))
    assert recon.frame0.valid.sum() > 40
    frame, _ = recon.frame([img.copy() for img in images])
    np.testing.assert_array_equal(frame.valid, recon.frame0.valid)
    np.testing.assert_allclose(frame.points[frame.valid], recon.frame0.points[frame.valid], atol=1e-6)
