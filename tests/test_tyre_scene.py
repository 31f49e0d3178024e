"""The tyre paper's rig as a lab runs it: wide-angle lenses (86 degrees, ~10 % barrel at the
corners), an inner liner deflected 20 mm into a flat contact patch, stretched 1 % and 8 %."""
import numpy as np
import pytest

from pcstrain.analysis.strain import surface_strain
from pcstrain.dic.engine import DICSettings
from pcstrain.points import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.speckle import Speckle
from pcstrain.synth.tyre import DeflectedLiner, liner_images, liner_roi, paper_rig

pytestmark = pytest.mark.slow  # minutes of rendering: `make test-all` runs it, `make test` (CI) does not

HALF = (40.0, 30.0)  # speckled part of the liner, mm either side of the patch centre
STRETCHES = (0.01, 0.08)
DEFLECTION = 20.0


@pytest.fixture(scope="module")
def deflected_liner():
    """Reconstructed frames: round liner, then deflected 20 mm with 1 % and with 8 % stretch."""
    rig, R0, t0 = paper_rig("rational")
    ref = DeflectedLiner(R0, t0)
    states = [ref] + [ref.deformed(DEFLECTION, e) for e in STRETCHES]
    speckle = Speckle.random(2 * HALF[0], 2 * HALF[1], radius=0.7, density=0.5, seed=3)
    rng = np.random.default_rng(0)
    images = [liner_images(rig, s, speckle, HALF, rng=rng) for s in states]
    roi = liner_roi(rig.reference, ref, HALF, inset=6.0)
    recon = StereoReconstructor(rig, [i.astype(float) for i in images[0]], DICSettings(step=8, order=2), roi=roi)
    frames = [recon.frame0] + [recon.frame([i.astype(float) for i in imgs])[0] for imgs in images[1:]]
    return states, frames


def test_scene_is_the_papers_rig_with_wide_lenses():
    rig, R0, t0 = paper_rig("rational")
    assert rig.baseline() == pytest.approx(346.8, abs=1e-9)
    left = rig.cameras["left"]
    assert left.model == "rational" and left.K[0, 0] == pytest.approx(729.2, abs=0.1)
    # Pan: the optical axis is 59.2 degrees from the liner's normal (layout Z).
    axis_layout = R0.T @ left.R[2]
    assert np.degrees(np.arccos(-axis_layout[2])) == pytest.approx(59.2, abs=1e-9)
    liner = DeflectedLiner(R0, t0, deflection=DEFLECTION)
    top = (liner.position([0.0], [0.0]) - t0) @ R0
    assert top[0, 2] == pytest.approx(DEFLECTION, abs=0.01)  # the patch centre pushed up 20 mm


def test_deflected_liner_in_3d_within_0_02_mm(deflected_liner):
    states, frames = deflected_liner
    f0 = frames[0]
    assert f0.valid.sum() > 150
    material = states[0].material(f0.points)
    for state, frame in zip(states, frames):
        ok = f0.valid & frame.valid
        assert ok.mean() > 0.95 * f0.valid.mean()
        err = np.linalg.norm(frame.points[ok] - state.position(material[ok, 0], material[ok, 1]), axis=1)
        assert err.max() <= 0.02, (state.stretch, err.max())


def test_strain_noise_band_at_1_and_8_percent(deflected_liner):
    states, frames = deflected_liner
    series = PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))
    field = surface_strain(series, "plane", spacing=2)
    for k, (e, limit) in enumerate(zip(STRETCHES, (0.001, 0.003)), start=1):
        # Truth: e along the rolling direction (the cameras' x, projected on the liner), none across.
        for name, true in (("e_xx", e), ("e_yy", 0.0), ("e_xy", 0.0)):
            err = field[name][k][np.isfinite(field[name][k])] - true
            assert len(err) > 100
            band = np.percentile(err, 95) - np.percentile(err, 5)
            assert band <= limit, (e, name, band)
            assert abs(np.median(err)) < limit / 2, (e, name, np.median(err))
