"""Wide-baseline rig inside a tyre (pan 59 degrees, baseline 350 mm, 230 mm from the surface):
a uniform 1 % in-plane strain reconstructed in 3-D."""
import numpy as np
import pytest

from pcstrain.analysis.strain import surface_strain
from pcstrain.dic.engine import DICSettings
from pcstrain.points import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import tyre_rig as synth_tyre_rig
from pcstrain.synth.speckle import Speckle

pytestmark = pytest.mark.slow  # minutes of rendering: `make test-all` runs it, `make test` (CI) does not

STRAIN = 0.01


@pytest.fixture(scope="module")
def tyre_rig():
    return synth_tyre_rig()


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


def test_reference_previous_follows_a_30_percent_stretch(tyre_rig, tmp_path):
    import cv2

    from pcstrain.pipeline.run import reconstruct_series

    rig, R0, t0 = tyre_rig
    speckle = Speckle.random(120, 100, radius=0.35, density=0.5, seed=6)
    plane_t = R0 @ np.array([-60.0, -50.0, 0.0]) + t0
    strains = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
    rng = np.random.default_rng(1)
    frames = []
    for k, e in enumerate(strains):
        pattern = lambda a, b, e=e: speckle.evaluate(a / (1 + e), b)  # noqa: E731
        paths = []
        for name, cam in rig.cameras.items():
            p = tmp_path / f"{name}_{k}.png"
            cv2.imwrite(str(p), render(cam, Plane(R0, plane_t), pattern, rng=rng, supersample=2))
            paths.append(p)
        frames.append(paths)
    roi = np.zeros((768, 1024), bool)
    roi[250:520, 800:900] = True  # seen by both cameras all the way to 30 %
    series = reconstruct_series(rig, frames, tmp_path / "out", DICSettings(step=12), roi=roi, reference="previous")
    ab = (series.positions[0] - plane_t) @ R0[:, :2]
    for k, e in enumerate(strains):
        ok = series.valid[k]
        true = np.column_stack([ab[:, 0] * (1 + e), ab[:, 1], np.zeros(len(ab))]) @ R0.T + plane_t
        rmse = np.sqrt(np.mean(np.sum((series.positions[k][ok] - true[ok]) ** 2, axis=1)))
        assert ok.mean() > 0.95, (k, ok.mean())
        assert rmse < 0.005, (k, rmse)  # increments add their errors: ~0.0005 mm per frame here


def test_curved_liner_stretched_and_bulged_in_3d(tyre_rig):
    from pcstrain.synth.scenes import CurvedPatch

    rig, R0, t0 = tyre_rig
    speckle = Speckle.random(120, 100, radius=0.35, density=0.5, seed=7)
    ref = CurvedPatch(R0, R0 @ np.array([-60.0, -50.0, 0.0]) + t0, a0=60.0, b0=50.0)
    cur = ref.deformed(stretch=STRAIN, bulge=0.5)
    rng = np.random.default_rng(3)

    def images(surface):
        return [render(c, surface, speckle.evaluate, rng=rng, supersample=2).astype(float) for c in rig.cameras.values()]

    recon = StereoReconstructor(rig, images(ref), DICSettings(step=16))
    f1, _ = recon.frame(images(cur))
    f0 = recon.frame0
    ok = f0.valid & f1.valid
    assert ok.sum() > 400
    q = (f0.points[ok] - ref.t) @ R0  # material coordinates of each reference point (unstretched)
    assert np.sqrt(np.mean(np.sum((f0.points[ok] - ref.position(q[:, 0], q[:, 1])) ** 2, axis=1))) < 0.005
    rmse = np.sqrt(np.mean(np.sum((f1.points[ok] - cur.position(q[:, 0], q[:, 1])) ** 2, axis=1)))
    assert rmse <= 0.005
