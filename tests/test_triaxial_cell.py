"""Zone strains through a water-filled cell on exactly ray-traced images (noise 1 grey level):
the hoop radial strain, nu and the small-strain modulus at the triaxial paper's strain levels.

One reference and three compressed states (0.01 %, 0.1 % and 2.5 % axial, nu 0.3) share
one reconstruction; the cameras are the demo rig's cut to the window holding the
specimen's visible arc. ``benchmarks/bench_triaxial_radial.py`` adds 0.05 % and 1 %.
"""
import numpy as np
import pytest

from pcstrain.analysis.cylinder import secant_modulus, zone_strains
from pcstrain.analysis.strain import surface_strain
from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.series import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.rigs import triaxial_window_rig
from pcstrain.synth.scenes import CylinderSpecimen, render_specimen, specimen_speckle

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
LEVELS = (0.0, -0.0001, -0.001, -0.025)
NU = 0.3


def compressed_series(levels, shift=(0.0, 0.0, 0.0), step=10):
    """Reconstructed series of the specimen compressed to each axial strain of ``levels`` (first 0)."""
    rig = Rig(triaxial_window_rig().cameras, cell=CELL)
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    rng = np.random.default_rng(0)
    images = [[render_specimen(c, specimen.deformed(axial=ea, radial=-NU * ea, shift=shift if ea else (0, 0, 0)),
                               speckle, CELL, rng=rng).astype(float) for c in rig.cameras.values()] for ea in levels]
    recon = StereoReconstructor(rig, images[0], DICSettings(step=step))
    frames = [recon.frame0] + [recon.frame(im)[0] for im in images[1:]]
    return PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))


@pytest.fixture(scope="module")
def zones():
    return zone_strains(surface_strain(compressed_series(LEVELS), "cylinder"))


def test_hoop_radial_strain_within_1e5_at_every_level(zones):
    ea = np.array(LEVELS)
    for name, z in zones.items():
        assert np.abs(z.radial + NU * ea).max() <= 1e-5, name
        assert np.abs(z.axial_gauge - ea).max() <= 1e-5, name


def test_nu_at_0_1_percent_and_modulus_at_0_01_percent(zones):
    z = zones["H"]
    stress = -60_000.0 * np.array(LEVELS)
    E, nu = secant_modulus(stress, z.axial, z.radial)
    assert abs(nu[2] - NU) <= 0.01 * NU
    assert abs(E[1] - 60_000.0) <= 0.02 * 60_000.0
