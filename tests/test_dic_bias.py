"""DIC's systematic sub-pixel error does not become a strain error on small strains.

The interpolant's error is periodic in the displacement's fraction of a pixel; where a
field spans less than a pixel of displacement (0.1 % strain over 200 px), its slope at
zero displacement is a relative error of the strain. On speckle of 0.67 px Gaussian
radius (what the cell's curved wall foreshortens 1 px speckle to near the edge of the
visible arc), noise-free and unquantised, the slope of u(x) under 0.1 % stretch was 1.7 %
off without a prefilter and is 0.3 % off with the 0.8 px Gaussian prefilter the stereo
reconstruction tracks every camera with.
"""
import numpy as np
import pytest

from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.stereo.reconstruct import TRACK_PREFILTER
from pcstrain.synth.speckle import Speckle, render_speckle

W, H = 200, 72
STRETCH = 1e-3
CLEAN = dict(noise=0.0, supersample=4, dark=30 * 256, bright=220 * 256, bits=16)  # 1/256 grey-level steps


@pytest.fixture(scope="module")
def fine_speckle_pair():
    sp = Speckle.random(W, H, radius=1.0, density=0.5, seed=1)
    ref = render_speckle(sp, W, H, **CLEAN).astype(float) / 256
    cur = render_speckle(sp, W, H, lambda x, y: (x / (1 + STRETCH), y), **CLEAN).astype(float) / 256
    return ref, cur


def _slope_error(ref, cur, settings):
    r = correlate(ref, cur, settings)
    assert r.valid.sum() >= 60
    return np.polyfit(r.centres[r.valid, 0], r.u[r.valid], 1)[0] / STRETCH - 1


def test_small_strain_has_no_interpolation_bias_with_the_tracking_prefilter(fine_speckle_pair):
    assert abs(_slope_error(*fine_speckle_pair, DICSettings(step=10, prefilter_sigma=TRACK_PREFILTER))) <= 0.005
    # Without the prefilter the same field is off by more than 1 %: the fault this guards against.
    assert abs(_slope_error(*fine_speckle_pair, DICSettings(step=10, prefilter_sigma=0.0))) > 0.01
