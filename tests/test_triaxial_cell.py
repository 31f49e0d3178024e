"""Zone strains through a water-filled cell on exactly ray-traced images (noise 1 grey level):
radial strain, nu and the small-strain modulus at the triaxial paper's strain levels.

One reference and compressed states at 0.01, 0.05, 0.1, 1 and 2.5 % axial strain (nu 0.3)
share one reconstruction; the cameras are the demo rig's cut to the 560 x 512 window that
holds the specimen's visible arc (step 10, 1115 points in H, 384 in H/3).

The bias that held nu at 0.1 % 1.9 % off was DIC's: the interpolant's sub-pixel error,
whose slope at zero displacement is a relative strain error where the displacement spans
under a pixel (the circumferential displacement at 0.1 % does); the 0.8 px prefilter
removes it (11 noise draws: nu at 0.1 % +1.4 % -> +0.3 % mean). The zone fit
(``e_radial_fit``, ``e_axial_fit``) halves the noise of the point-strain means.
``benchmarks/bench_triaxial_noise.py`` repeats this over noise draws.
"""
import numpy as np
import pytest

from pcstrain.analysis.cylinder import secant_modulus, zone_strains
from pcstrain.analysis.strain import surface_strain
from pcstrain.analysis.triaxial import zone_axial, zone_radial
from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.points import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.rigs import triaxial_window_rig
from pcstrain.synth.scenes import compressed_cell_images

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
LEVELS = (0.0, -0.0001, -0.0005, -0.001, -0.01, -0.025)
NU = 0.3


@pytest.fixture(scope="module")
def thin_band():
    """The fast scene: a 560 x 96 band of the same window, noise-free, 0 and 0.1 % axial (about 130 points)."""
    rig = Rig(triaxial_window_rig(560, 96).cameras, cell=CELL)
    return rig, compressed_cell_images(list(rig.cameras.values()), CELL, (0.0, -0.001), NU, noise=0.0)


def _zone_h(rig, images, settings):
    recon = StereoReconstructor(rig, images[0], settings)
    frames = [recon.frame0] + [recon.frame(im)[0] for im in images[1:]]
    series = PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))
    return zone_strains(surface_strain(series, "cylinder"), {"H": (0.0, 1.0)})["H"]


def test_nu_at_0_1_percent_has_no_dic_bias(thin_band):
    """Noise-free, so what is left is bias: nu from the zone fit 0.1 % off (0.9 % without the DIC prefilter)."""
    z = _zone_h(*thin_band, DICSettings(step=10))
    assert z.n_points[0] >= 100
    assert abs(-z.radial_fit[1] / z.axial_fit[1] - NU) <= 0.004 * NU
    assert abs(z.radial_fit[1] - 0.001 * NU) <= 1e-6


@pytest.fixture(scope="module")
def zones():
    rig = Rig(triaxial_window_rig().cameras, cell=CELL)
    images = compressed_cell_images(list(rig.cameras.values()), CELL, LEVELS, NU)
    recon = StereoReconstructor(rig, images[0], DICSettings(step=10))
    frames = [recon.frame0] + [recon.frame(im)[0] for im in images[1:]]
    series = PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))
    return zone_strains(surface_strain(series, "cylinder"))


@pytest.mark.slow
def test_zone_radial_and_gauge_strain_at_every_level(zones):
    ea = np.array(LEVELS)
    for name, gauge_floor in (("H", 1e-5), ("H/3", 2.5e-5)):
        z = zones[name]
        for radial in (z.radial, z.radial_fit):
            assert np.abs(radial + NU * ea).max() <= 1e-5, name
        assert np.abs(z.axial_gauge - ea).max() <= gauge_floor, name
        assert np.abs(z.axial_fit - ea).max() <= gauge_floor, name


@pytest.mark.slow
def test_nu_at_0_1_percent_and_modulus_at_0_01_percent(zones):
    z = zones["H"]
    E, nu = secant_modulus(-60_000.0 * np.array(LEVELS), zone_axial(z), zone_radial(z))
    assert abs(nu[3] - NU) <= 0.01 * NU
    assert abs(E[1] - 60_000.0) <= 0.02 * 60_000.0
