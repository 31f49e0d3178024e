"""Wide-baseline rig inside a tyre (pan 59 degrees, baseline 350 mm, 230 mm from the surface):
a uniform 1 % in-plane strain reconstructed in 3-D."""
import numpy as np
import pytest

from pcstrain.analysis.strain import surface_strain
from pcstrain.camera.rig import Rig
from pcstrain.design.layout import rig_cameras
from pcstrain.dic.engine import DICSettings
from pcstrain.series import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import Plane, render
from pcstrain.synth.speckle import Speckle

STRAIN = 0.01


@pytest.fixture(scope="module")
def tyre_rig():
    # Distance to the patch 230 mm with a 350 mm baseline: height sqrt(230^2 - 175^2).
    Z = np.sqrt(230.0 ** 2 - 175.0 ** 2)
    left, right = rig_cameras(350.0, Z, np.radians(59.0), 1800.0, (1024, 768))
    # World frame of calibration.json: the first camera's.
    R0, t0 = left.R.copy(), left.t.copy()
    for cam in (left, right):
        cam.t = cam.t - cam.R @ R0.T @ t0
        cam.R = cam.R @ R0.T
    return Rig({"left": left, "right": right}), R0, t0


def test_uniform_one_percent_strain_in_3d(tyre_rig):
    rig, R0, t0 = tyre_rig
    speckle = Speckle.random(120, 100, radius=0.35, density=0.5, seed=5)
    # The tyre's inner surface patch: the plane z = 0 of the layout's world, seen from above.
    plane_R = R0 @ np.diag([1.0, 1.0, 1.0])
    plane_t = R0 @ np.array([-60.0, -50.0, 0.0]) + t0
    rng = np.random.default_rng(0)

    def images(e):
        pattern = lambda a, b: speckle.evaluate(a / (1 + e), b)  # noqa: E731 - stretched along a
        return [render(c, Plane(plane_R, plane_t), pattern, rng=rng, noise=1.0, supersample=2).astype(float)
                for c in rig.cameras.values()]

    recon = StereoReconstructor(rig, images(0.0), DICSettings(step=16))
    f1, _ = recon.frame(images(STRAIN))
    f0 = recon.frame0
    ok = f0.valid & f1.valid
    assert ok.sum() > 500
    # Truth: material point (a, b) on the plane moves to (a (1 + e), b).
    ab = (f0.points[ok] - plane_t) @ plane_R[:, :2]
    true = (np.column_stack([ab[:, 0] * (1 + STRAIN), ab[:, 1], np.zeros(ok.sum())]) @ plane_R.T + plane_t)
    rmse = np.sqrt(np.mean(np.sum((f1.points[ok] - true) ** 2, axis=1)))
    assert rmse <= 0.005
    # And the strain from the reconstructed clouds (CST) is the 1 % applied.
    series = PointSeries.from_arrays(np.stack([f0.points, f1.points]), valid=np.stack([f0.valid, f1.valid]))
    field = surface_strain(series, "plane", spacing=3)
    e_along = np.nanmedian(np.abs(field["e_1"][1]))
    assert e_along == pytest.approx(STRAIN, abs=3e-4)
