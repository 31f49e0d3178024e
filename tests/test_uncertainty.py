"""Per-point uncertainty: predicted standard deviations against the scatter of repeated noise draws.

Each scene is rendered once without noise; every draw adds fresh Gaussian noise to both
images, so the spread over draws is the measurement's own noise. Predictions must lie
within 20 % of the measured scatter (RMS over points of each point's spread over 20 draws).
"""
import numpy as np
import pytest

from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.synth.speckle import Speckle, render_speckle

DRAWS = 20
SIZE = 128
NOISE = 2.0


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


@pytest.fixture(scope="module")
def speckle_pair():
    sp = Speckle.random(SIZE, SIZE, radius=1.5, density=0.5, seed=3)
    c = SIZE / 2
    ref = render_speckle(sp, SIZE, SIZE, noise=0.0).astype(float)
    cur = render_speckle(sp, SIZE, SIZE, lambda x, y: ((x - c) / 1.03 + c - 0.37, y + 0.21), noise=0.0).astype(float)
    return ref, cur


@pytest.mark.parametrize("order", [1, pytest.param(2, marks=pytest.mark.slow)])  # ratios 1.04/1.02, 1.02/1.02
def test_match_sigma_predicts_scatter(speckle_pair, order):
    ref, cur = speckle_pair
    rng = np.random.default_rng(7)
    disp, sigma = [], []
    for _ in range(DRAWS):
        res = correlate(ref + rng.normal(0, NOISE, ref.shape), cur + rng.normal(0, NOISE, cur.shape),
                        DICSettings(subset=21, step=12, order=order))
        disp.append(np.column_stack([res.u, res.v]))
        sigma.append(res.sigma)
    disp, sigma = np.array(disp), np.array(sigma)
    ok = np.all(np.isfinite(disp), axis=(0, 2)) & np.all(np.isfinite(sigma), axis=(0, 2))
    assert ok.sum() >= 40
    measured = np.std(disp[:, ok], axis=0, ddof=1)  # (points, 2)
    predicted = np.sqrt(np.mean(sigma[:, ok] ** 2, axis=0))
    for axis in (0, 1):
        ratio = _rms(predicted[:, axis]) / _rms(measured[:, axis])
        assert 0.8 <= ratio <= 1.2, (axis, ratio)
